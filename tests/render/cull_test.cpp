// The host cull may only drop triangles that cannot cover a pixel centre: checked against a
// brute-force coverage test of every pixel centre, on random small triangles and on huge ones
// that reach far outside the image (where the cull clamps screen coordinates).
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "render/triangle_cull.h"

namespace a3d::render {
namespace {

constexpr int kW = 64, kH = 48;
constexpr float kTan = 0.5f;  // tan(half fov) in both axes

// Camera at the origin looking down −z (identity camera_from_world).
CullView test_view() {
  CullView v;
  v.camera_from_world = Eigen::Matrix4f::Identity();
  v.tan_half_x = kTan;
  v.tan_half_y = kTan;
  v.width = kW;
  v.height = kH;
  v.near_plane = 0.1f;
  return v;
}

// Skinned-vertex layout: position vec4 + normal vec4 per vertex.
void push_vertex(std::vector<float>& verts, float px, float py, float depth) {
  // Pixel (px, py) at camera depth `depth` (camera.h: u = (x_ndc + 1)·W/2, y down).
  const float x = ((px / kW) * 2.0f - 1.0f) * kTan * depth, y = -((py / kH) * 2.0f - 1.0f) * kTan * depth;
  verts.insert(verts.end(), {x, y, -depth, 1.0f, 0.0f, 0.0f, 1.0f, 0.0f});
}

// Does any pixel centre lie inside (or on the edge of) the screen triangle?
bool covers_a_centre(const float (&p)[3][2]) {
  auto edge = [](const float* a, const float* b, float x, float y) {
    return (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
  };
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const float cx = x + 0.5f, cy = y + 0.5f;
      const float e0 = edge(p[0], p[1], cx, cy), e1 = edge(p[1], p[2], cx, cy), e2 = edge(p[2], p[0], cx, cy);
      if ((e0 >= 0 && e1 >= 0 && e2 >= 0) || (e0 <= 0 && e1 <= 0 && e2 <= 0)) {
        if (e0 == 0 && e1 == 0 && e2 == 0) continue;  // degenerate
        return true;
      }
    }
  return false;
}

TEST(TriangleCull, KeepsEveryTriangleThatCoversAPixelCentre) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> pos(-20.0f, kW + 20.0f), size(0.05f, 3.0f), huge(-4000.0f, 4000.0f),
      unit(-1.0f, 1.0f);
  std::vector<float> verts;
  std::vector<uint32_t> indices;
  std::vector<std::array<std::array<float, 2>, 3>> screen;
  for (int t = 0; t < 6000; ++t) {
    const bool big = t % 10 == 0;
    const float bx = pos(rng), by = pos(rng) * kH / kW, s = size(rng);
    std::array<std::array<float, 2>, 3> tri;
    for (auto& c : tri) c = big ? std::array<float, 2>{huge(rng), huge(rng)} : std::array<float, 2>{bx + s * unit(rng), by + s * unit(rng)};
    for (const auto& c : tri) {
      indices.push_back(static_cast<uint32_t>(verts.size() / 8));
      push_vertex(verts, c[0], c[1], 2.0f);
    }
    screen.push_back(tri);
  }
  // Two vertices far beyond the same corner, the third inside: clamping must not make it look
  // degenerate.
  for (const std::array<std::array<float, 2>, 3> tri :
       {std::array<std::array<float, 2>, 3>{{{-500.0f, -400.0f}, {-900.0f, -300.0f}, {30.0f, 20.0f}}},
        std::array<std::array<float, 2>, 3>{{{kW + 800.0f, kH + 900.0f}, {kW + 300.0f, kH + 700.0f}, {5.0f, 40.0f}}}}) {
    for (const auto& c : tri) {
      indices.push_back(static_cast<uint32_t>(verts.size() / 8));
      push_vertex(verts, c[0], c[1], 2.0f);
    }
    screen.push_back(tri);
  }
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), verts.size() / 8, indices.data(), screen.size(), test_view(), scratch, kept);
  std::vector<bool> is_kept(screen.size(), false);
  for (size_t k = 0; k < kept.size(); ++k) {
    ASSERT_LT(kept.data()[k], screen.size());
    if (k > 0) EXPECT_LT(kept.data()[k - 1], kept.data()[k]) << "kept triangles are in mesh order";
    is_kept[kept.data()[k]] = true;
  }
  size_t covering = 0, dropped = 0;
  for (size_t t = 0; t < screen.size(); ++t) {
    float p[3][2];
    for (int i = 0; i < 3; ++i) {
      p[i][0] = screen[t][i][0];
      p[i][1] = screen[t][i][1];
    }
    const bool covers = covers_a_centre(p);
    covering += covers;
    dropped += !is_kept[t];
    if (covers) EXPECT_TRUE(is_kept[t]) << "triangle " << t << " covers a pixel centre but was culled";
  }
  EXPECT_TRUE(is_kept[screen.size() - 1] && is_kept[screen.size() - 2]);
  // The test means something only if both cases occur often.
  EXPECT_GT(covering, 1000u);
  EXPECT_GT(dropped, 1000u);
}

TEST(TriangleCull, KeepsTrianglesReachingTheNearPlane) {
  std::vector<float> verts;
  push_vertex(verts, 10.0f, 10.0f, 2.0f);
  push_vertex(verts, 10.2f, 10.1f, 2.0f);
  push_vertex(verts, 10.1f, 10.2f, 0.05f);  // in front of the near plane
  const std::vector<uint32_t> indices = {0, 1, 2};
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), 3, indices.data(), 1, test_view(), scratch, kept);
  ASSERT_EQ(kept.size(), 1u);
  EXPECT_EQ(kept.data()[0], 0u);
}

// Unit cube with outward faces counter-clockwise; `split` duplicates the vertices per face (as
// glTF does at uv seams), which must still count as closed.
void cube(bool split, std::vector<Eigen::Vector3f>& pos, std::vector<uint32_t>& idx) {
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  auto corner = [](int i) { return Eigen::Vector3f(i & 1 ? 1.f : -1.f, i & 2 ? 1.f : -1.f, i & 4 ? 1.f : -1.f); };
  pos.clear();
  idx.clear();
  if (!split)
    for (int i = 0; i < 8; ++i) pos.push_back(corner(i));
  for (const auto& f : faces) {
    uint32_t q[4];
    for (int k = 0; k < 4; ++k) {
      if (split) {
        q[k] = static_cast<uint32_t>(pos.size());
        pos.push_back(corner(f[k]));
      } else {
        q[k] = static_cast<uint32_t>(f[k]);
      }
    }
    idx.insert(idx.end(), {q[0], q[1], q[2], q[0], q[2], q[3]});
  }
}

// Skinned-vertex layout (position vec4 + normal vec4) of plain positions.
std::vector<float> as_skinned(const std::vector<Eigen::Vector3f>& pos) {
  std::vector<float> verts;
  for (const auto& p : pos) verts.insert(verts.end(), {p.x(), p.y(), p.z(), 1, 0, 0, 1, 0});
  return verts;
}

// The outward winding closed_parts + part_windings give a mesh's triangles: +1 / −1 when the
// whole mesh is one closed part (the same for every triangle), 0 when no part is closed.
int whole_mesh_winding(const std::vector<Eigen::Vector3f>& pos, const std::vector<uint32_t>& idx) {
  const ClosedParts parts = closed_parts(pos, idx);
  std::vector<double> volumes;
  std::vector<int8_t> winding;
  part_windings(as_skinned(pos).data(), idx.data(), parts, volumes, winding);
  if (winding.empty()) return 0;
  for (int8_t w : winding)
    if (w != winding.front()) return 99;  // mixed: not one closed mesh
  if (winding.front() != 0 && (parts.count != 1 || parts.closed_triangles != idx.size() / 3)) return 99;
  return winding.front();
}

TEST(TriangleCull, ClosedWindingOfCubes) {
  std::vector<Eigen::Vector3f> pos;
  std::vector<uint32_t> idx;
  for (bool split : {false, true}) {
    cube(split, pos, idx);
    EXPECT_EQ(whole_mesh_winding(pos, idx), 1) << "split " << split;
    std::vector<uint32_t> flipped = idx;
    for (size_t t = 0; t < flipped.size(); t += 3) std::swap(flipped[t + 1], flipped[t + 2]);
    EXPECT_EQ(whole_mesh_winding(pos, flipped), -1);
    std::vector<uint32_t> open(idx.begin(), idx.end() - 6);  // one face missing
    EXPECT_EQ(whole_mesh_winding(pos, open), 0);
    std::vector<uint32_t> inconsistent = idx;
    std::swap(inconsistent[1], inconsistent[2]);  // one triangle wound the other way
    EXPECT_EQ(whole_mesh_winding(pos, inconsistent), 0);
  }
}

// A closed cube seen from outside: with its winding given, exactly the faces turned away from
// the camera are dropped, and none when the cube reaches the near plane.
TEST(TriangleCull, DropsBackFacesOfClosedMeshes) {
  std::vector<Eigen::Vector3f> pos;
  std::vector<uint32_t> idx;
  cube(false, pos, idx);
  const Eigen::Vector3f eye(1.5f, 1.2f, 6.0f);  // camera looking down −z from +z, off axis
  std::vector<float> verts;
  for (const auto& p : pos) verts.insert(verts.end(), {p.x(), p.y(), p.z() - eye.z(), 1, 0, 0, 1, 0});
  for (size_t i = 0; i < pos.size(); ++i) {
    verts[8 * i] -= eye.x();
    verts[8 * i + 1] -= eye.y();
  }
  ASSERT_GT(signed_volume(verts.data(), idx.data(), idx.size() / 3), 0.0);
  const ClosedParts parts = closed_parts(pos, idx);
  std::vector<double> volumes;
  std::vector<int8_t> winding;
  part_windings(verts.data(), idx.data(), parts, volumes, winding);
  ASSERT_EQ(winding, std::vector<int8_t>(12, 1));
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(kept.size(), 12u) << "two-sided keeps everything in view";
  view.triangle_winding = winding.data();
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  // Seen from (1.5, 1.2, 6) relative to the cube: the +z, +x and +y faces face the camera.
  std::vector<uint32_t> expected;
  for (uint32_t t = 0; t < 12; ++t) {
    const Eigen::Vector3f a = pos[idx[3 * t]], b = pos[idx[3 * t + 1]], c = pos[idx[3 * t + 2]];
    const Eigen::Vector3f n = (b - a).cross(c - a);
    if (n.dot(eye - a) > 0) expected.push_back(t);
  }
  ASSERT_EQ(expected.size(), 6u);
  ASSERT_EQ(kept.size(), expected.size());
  for (size_t k = 0; k < expected.size(); ++k) EXPECT_EQ(kept.data()[k], expected[k]);
  const std::vector<int8_t> other_side_out(12, -1);  // the complementary faces
  view.triangle_winding = other_side_out.data();
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(kept.size(), 6u);
  view.triangle_winding = winding.data();
  view.near_plane = 5.5f;  // cuts the cube open: back faces may show, keep all
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(kept.size(), 12u);
}

// A closed cube and an open one (a face missing) in one mesh: only the closed part's triangles
// get a winding, and only its back faces are dropped.
TEST(TriangleCull, ClosedPartsOfAMixedMesh) {
  std::vector<Eigen::Vector3f> pos, pos2;
  std::vector<uint32_t> idx, idx2;
  cube(true, pos, idx);
  cube(false, pos2, idx2);
  idx2.resize(idx2.size() - 6);  // open
  const uint32_t base = static_cast<uint32_t>(pos.size());
  for (auto& p : pos2) pos.push_back(p + Eigen::Vector3f(0.0f, 0.0f, -3.0f));  // behind the first
  const size_t closed_triangles = idx.size() / 3;
  for (uint32_t i : idx2) idx.push_back(base + i);
  const ClosedParts parts = closed_parts(pos, idx);
  EXPECT_EQ(parts.count, 1u);
  EXPECT_EQ(parts.closed_triangles, closed_triangles);
  for (size_t t = 0; t < idx.size() / 3; ++t)
    EXPECT_EQ(parts.part_of_triangle[t] == ClosedParts::kOpen, t >= closed_triangles) << t;

  const Eigen::Vector3f eye(1.5f, 1.2f, 6.0f);
  std::vector<float> verts;
  for (const auto& p : pos) verts.insert(verts.end(), {p.x() - eye.x(), p.y() - eye.y(), p.z() - eye.z(), 1, 0, 0, 1, 0});
  std::vector<double> volumes;
  std::vector<int8_t> winding;
  part_windings(verts.data(), idx.data(), parts, volumes, winding);
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  const std::vector<uint32_t> two_sided(kept.data(), kept.data() + kept.size());
  // Expected: of the two-sided survivors, the open cube's all and the closed cube's front faces.
  std::vector<uint32_t> expected;
  size_t dropped = 0;
  for (uint32_t t : two_sided) {
    const Eigen::Vector3f a = pos[idx[3 * t]], b = pos[idx[3 * t + 1]], c = pos[idx[3 * t + 2]];
    const bool front = (b - a).cross(c - a).dot(eye - a) > 0;
    if (t >= closed_triangles || front) expected.push_back(t); else ++dropped;
  }
  EXPECT_GE(dropped, 4u) << "the closed cube has back faces in view";
  view.triangle_winding = winding.data();
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(std::vector<uint32_t>(kept.data(), kept.data() + kept.size()), expected);
  view.near_plane = 5.5f;  // the closed cube reaches the near plane: keep everything
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(std::vector<uint32_t>(kept.data(), kept.data() + kept.size()), two_sided);
}

// Vulkan's coverage rule, written independently of the cull from the spec's definition: the
// corners snapped to 1/256 px (round to nearest even), a centre covered when strictly inside, or
// on an edge that is a top edge (horizontal, the triangle below it) or a left edge (not
// horizontal, the triangle to its right); nothing for zero area. y grows downwards.
struct SpecTriangle {
  int64_t x[3], y[3];  // 256 × (window coordinate − 0.5): the centre of pixel k is at 256·k
  int64_t twice_area = 0;
  bool covers(int px, int py) const {
    if (twice_area == 0) return false;
    const int64_t cx = int64_t{px} * 256, cy = int64_t{py} * 256;
    const int64_t inward = twice_area > 0 ? 1 : -1;
    for (int i = 0; i < 3; ++i) {
      const int j = (i + 1) % 3;
      const int64_t ex = x[j] - x[i], ey = y[j] - y[i];
      const int64_t f = (ex * (cy - y[i]) - ey * (cx - x[i])) * inward;
      if (f > 0) continue;
      if (f < 0) return false;
      const bool top = ey == 0 && ex * inward > 0;   // moving +y from the edge goes inside
      const bool left = ey != 0 && -ey * inward > 0;  // moving +x from the edge goes inside
      if (!top && !left) return false;
    }
    return true;
  }
  // On the boundary of the closed triangle: where the tie rules decide.
  bool on_boundary(int px, int py) const {
    if (twice_area == 0) return false;
    const int64_t cx = int64_t{px} * 256, cy = int64_t{py} * 256;
    bool zero = false;
    for (int i = 0; i < 3; ++i) {
      const int j = (i + 1) % 3;
      const int64_t f = ((x[j] - x[i]) * (cy - y[i]) - (y[j] - y[i]) * (cx - x[i])) * (twice_area > 0 ? 1 : -1);
      if (f < 0) return false;
      zero |= f == 0;
    }
    return zero;
  }
};

SpecTriangle spec_triangle(const float* a, const float* b, const float* c) {
  SpecTriangle t;
  const float* p[3] = {a, b, c};
  for (int i = 0; i < 3; ++i) {
    t.x[i] = static_cast<int64_t>(std::nearbyint((p[i][0] - 0.5f) * 256.0f));
    t.y[i] = static_cast<int64_t>(std::nearbyint((p[i][1] - 0.5f) * 256.0f));
  }
  t.twice_area = (t.x[1] - t.x[0]) * (t.y[2] - t.y[0]) - (t.y[1] - t.y[0]) * (t.x[2] - t.x[0]);
  return t;
}

// With a small-triangle target, every triangle covering a pixel centre (by the spec's rule on
// the snapped corners) is either kept for the device or rasterised into the target, and each
// target pixel names the nearest covering triangle among those the target received.
TEST(TriangleCull, SmallTrianglesAreRasterisedExactly) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> pos(-3.0f, kW + 3.0f), size(0.05f, 4.0f), depth(1.0f, 3.0f);
  std::vector<float> verts;
  std::vector<uint32_t> idx;
  const int count = 3000;
  for (int t = 0; t < count; ++t) {
    const float cx = pos(rng), cy = pos(rng), s = size(rng);
    for (int k = 0; k < 3; ++k) {
      // Every fourth triangle on the 1/256 grid through pixel centres, so that centres fall on
      // edges and corners and the tie rules decide.
      float px = cx + s * (rng() % 1000 / 500.0f - 1.0f), py = cy + s * (rng() % 1000 / 500.0f - 1.0f);
      if (t % 4 == 0) {
        px = std::round(px) + 0.5f;
        py = std::round(py) + 0.5f;
      }
      push_vertex(verts, px, py, depth(rng));
      idx.push_back(static_cast<uint32_t>(idx.size()));
    }
  }
  std::vector<uint32_t> ids(kW * kH, 0);
  std::vector<float> zbuf(kW * kH, std::numeric_limits<float>::infinity());
  SmallTriangleTarget small{ids.data(), zbuf.data(), 4};
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), verts.size() / 8, idx.data(), count, view, scratch, kept, &small);
  // Brute force on the window positions the cull computed (scratch: x, y, depth).
  auto corner = [&](int t, int k) { return scratch.screen.data() + 3 * (3 * t + k); };
  std::vector<SpecTriangle> spec;
  for (int t = 0; t < count; ++t) spec.push_back(spec_triangle(corner(t, 0), corner(t, 1), corner(t, 2)));
  std::vector<bool> is_kept(count, false);
  for (size_t k = 0; k < kept.size(); ++k) is_kept[kept.data()[k]] = true;
  ASSERT_GT(kept.size(), 0u);
  ASSERT_LT(kept.size(), count / 2u) << "most triangles are small";
  int host_pixels = 0, on_edge = 0;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const float px = x + 0.5f, py = y + 0.5f;
      float nearest = std::numeric_limits<float>::infinity();
      bool covered_by_host_triangle = false;
      for (int t = 0; t < count; ++t) {
        on_edge += !is_kept[t] && spec[t].on_boundary(x, y);
        if (!spec[t].covers(x, y)) continue;
        if (is_kept[t]) continue;  // the device draws it
        covered_by_host_triangle = true;
        const float *a = corner(t, 0), *b = corner(t, 1), *c = corner(t, 2);
        auto edge = [&](const float* p, const float* q) {
          return (q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0]);
        };
        const float area = edge(a, b) + edge(b, c) + edge(c, a);
        const float la = edge(b, c) / area, lb = edge(c, a) / area, lc = edge(a, b) / area;
        nearest = std::min(nearest, 1.0f / (la / a[2] + lb / b[2] + lc / c[2]));
      }
      const uint32_t id = ids[y * kW + x];
      EXPECT_EQ(id != 0, covered_by_host_triangle) << x << "," << y;
      if (id == 0) continue;
      ++host_pixels;
      EXPECT_FALSE(is_kept[id - 1]);
      EXPECT_TRUE(spec[id - 1].covers(x, y)) << x << "," << y;
      EXPECT_NEAR(zbuf[y * kW + x], nearest, 1e-4f * nearest) << x << "," << y;
    }
  EXPECT_GT(host_pixels, 100);
  EXPECT_GT(on_edge, 100) << "the tie rules must be exercised";
}

// Triangles sharing edges that run through pixel centres (a grid of squares, each split along a
// diagonal, corners on pixel centres): the top-left rule gives every centre of the covered
// region to exactly one triangle, whichever way the triangles are wound.
TEST(TriangleCull, SharedEdgesCoverEachCentreOnce) {
  std::vector<float> verts;
  std::vector<uint32_t> idx;
  const int x0 = 5, y0 = 4, cell = 3, cells = 8;
  auto vertex = [&](int i, int j) {
    push_vertex(verts, x0 + cell * i + 0.5f, y0 + cell * j + 0.5f, 2.0f);
    return static_cast<uint32_t>(verts.size() / 8 - 1);
  };
  for (int j = 0; j < cells; ++j)
    for (int i = 0; i < cells; ++i) {
      const uint32_t a = vertex(i, j), b = vertex(i + 1, j), c = vertex(i + 1, j + 1), d = vertex(i, j + 1);
      if ((i + j) % 2 == 0) {
        idx.insert(idx.end(), {a, b, c, a, c, d});
      } else {
        idx.insert(idx.end(), {a, d, b, b, d, c});  // the other diagonal, the other winding
      }
    }
  const size_t triangles = idx.size() / 3;
  std::vector<int> coverage(kW * kH, 0);
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  for (size_t t = 0; t < triangles; ++t) {
    std::vector<uint32_t> ids(kW * kH, 0);
    std::vector<float> zbuf(kW * kH, std::numeric_limits<float>::infinity());
    SmallTriangleTarget all{ids.data(), zbuf.data(), 1 << 20};
    cull_triangles(verts.data(), verts.size() / 8, idx.data() + 3 * t, 1, view, scratch, kept, &all);
    ASSERT_EQ(kept.size(), 0u) << "inside the image: the host takes it";
    for (int p = 0; p < kW * kH; ++p) coverage[p] += ids[p] != 0;
  }
  // The region: centres from the first row/column of corners (top, left: inclusive) to before
  // the last (bottom, right: exclusive).
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const bool inside = x >= x0 && x < x0 + cell * cells && y >= y0 && y < y0 + cell * cells;
      EXPECT_EQ(coverage[y * kW + x], inside ? 1 : 0) << x << "," << y;
    }
}

// What the device receives for a kept triangle beyond the near plane lands, after Vulkan's
// viewport transform, on the host's snapped position; nearer triangles arrive in clip space.
TEST(TriangleCull, DeviceVerticesLandOnTheSnappedPositions) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> pos(-30.0f, kW + 30.0f), depth(0.5f, 5.0f);
  std::vector<float> verts;
  std::vector<uint32_t> idx;
  for (int t = 0; t < 500; ++t)
    for (int k = 0; k < 3; ++k) {
      // Triangle 1 reaches far off the image (beyond where snapping fits 32 bits).
      const float px = t == 1 && k == 0 ? 3e7f : pos(rng);
      push_vertex(verts, px, pos(rng) * kH / kW, t == 0 && k == 2 ? 0.05f : depth(rng));
      idx.push_back(static_cast<uint32_t>(idx.size()));
    }
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), verts.size() / 8, idx.data(), idx.size() / 3, view, scratch, kept);
  ASSERT_GT(kept.size(), 100u);
  ASSERT_EQ(kept.vertices().size(), 3 * kept.size());
  ASSERT_EQ(kept.data()[0], 0u) << "the triangle reaching the near plane is kept";
  ASSERT_EQ(kept.data()[1], 1u) << "the huge triangle is kept";
  for (size_t k = 0; k < kept.size(); ++k)
    for (int c = 0; c < 3; ++c) {
      const uint32_t i = idx[3 * kept.data()[k] + c];
      const DeviceVertex& d = kept.vertices()[3 * k + c];
      const float* s = scratch.screen.data() + 3 * i;
      const float z = -verts[8 * i + 2];
      if (z <= view.near_plane * 1.001f) {
        EXPECT_FLOAT_EQ(d.w, z) << "clip space w is the depth";
        continue;
      }
      ASSERT_EQ(d.w, 1.0f);
      const float wx = (d.x + 1.0f) * 0.5f * kW, wy = (d.y + 1.0f) * 0.5f * kH;
      if (std::abs(s[0]) > 1e6f) {
        EXPECT_NEAR(wx, s[0], 1e-5f * std::abs(s[0])) << "unsnapped, but where it is";
        continue;
      }
      EXPECT_EQ(snap_to_subpixel(wx), snap_to_subpixel(s[0]));
      EXPECT_EQ(snap_to_subpixel(wy), snap_to_subpixel(s[1]));
      EXPECT_NEAR(wx, s[0], 1.0f / 512.0f);
      // camera.h's projection with Vulkan's [0, 1] depth: 0 at the near plane, 1 at the far.
      const float n = view.near_plane, f = view.far_plane;
      EXPECT_NEAR(d.z, (f / (f - n)) * (1.0f - n / z), 1e-6f);
    }
}

}  // namespace
}  // namespace a3d::render
