// The host cull may only drop triangles that cannot cover a pixel centre: checked against a
// brute-force coverage test of every pixel centre, on random small triangles and on huge ones
// that reach far outside the image (where the cull clamps screen coordinates).
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <array>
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

TEST(TriangleCull, ClosedWindingOfCubes) {
  std::vector<Eigen::Vector3f> pos;
  std::vector<uint32_t> idx;
  for (bool split : {false, true}) {
    cube(split, pos, idx);
    EXPECT_EQ(closed_winding(pos, idx), 1) << "split " << split;
    std::vector<uint32_t> flipped = idx;
    for (size_t t = 0; t < flipped.size(); t += 3) std::swap(flipped[t + 1], flipped[t + 2]);
    EXPECT_EQ(closed_winding(pos, flipped), -1);
    std::vector<uint32_t> open(idx.begin(), idx.end() - 6);  // one face missing
    EXPECT_EQ(closed_winding(pos, open), 0);
    std::vector<uint32_t> inconsistent = idx;
    std::swap(inconsistent[1], inconsistent[2]);  // one triangle wound the other way
    EXPECT_EQ(closed_winding(pos, inconsistent), 0);
  }
}

// A closed cube seen from outside: with the winding given, exactly the faces turned away from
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
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(kept.size(), 12u) << "two-sided keeps everything in view";
  view.closed_winding = 1;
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
  view.closed_winding = -1;  // the other side out: the complementary faces
  cull_triangles(verts.data(), pos.size(), idx.data(), idx.size() / 3, view, scratch, kept);
  EXPECT_EQ(kept.size(), 6u);
  view.closed_winding = 1;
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

// With a small-triangle target, every triangle covering a pixel centre is either kept for the
// device or rasterised into the target, and each target pixel names the nearest covering
// triangle among those the target received.
TEST(TriangleCull, SmallTrianglesAreRasterisedExactly) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> pos(-3.0f, kW + 3.0f), size(0.05f, 4.0f), depth(1.0f, 3.0f);
  std::vector<float> verts;
  std::vector<uint32_t> idx;
  std::vector<std::array<std::array<float, 2>, 3>> screen;
  std::vector<std::array<float, 3>> depths;
  for (int t = 0; t < 3000; ++t) {
    const float cx = pos(rng), cy = pos(rng), s = size(rng);
    std::array<std::array<float, 2>, 3> tri;
    std::array<float, 3> z;
    for (int k = 0; k < 3; ++k) {
      tri[k] = {cx + s * (rng() % 1000 / 500.0f - 1.0f), cy + s * (rng() % 1000 / 500.0f - 1.0f)};
      z[k] = depth(rng);
      push_vertex(verts, tri[k][0], tri[k][1], z[k]);
      idx.push_back(static_cast<uint32_t>(idx.size()));
    }
    screen.push_back(tri);
    depths.push_back(z);
  }
  std::vector<uint32_t> ids(kW * kH, 0);
  std::vector<float> zbuf(kW * kH, std::numeric_limits<float>::infinity());
  SmallTriangleTarget small{ids.data(), zbuf.data(), 4};
  CullView view = test_view();
  CullScratch scratch;
  KeptTriangles kept;
  cull_triangles(verts.data(), verts.size() / 8, idx.data(), idx.size() / 3, view, scratch, kept, &small);
  // Brute force on the screen positions the cull computed (scratch), so that both sides decide
  // centres on an edge from the same numbers.
  for (size_t t = 0; t < screen.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      screen[t][k] = {scratch.screen[3 * (3 * t + k)], scratch.screen[3 * (3 * t + k) + 1]};
      depths[t][k] = scratch.screen[3 * (3 * t + k) + 2];
    }
  std::vector<bool> is_kept(screen.size(), false);
  for (size_t k = 0; k < kept.size(); ++k) is_kept[kept.data()[k]] = true;
  ASSERT_GT(kept.size(), 0u);
  ASSERT_LT(kept.size(), screen.size() / 2) << "most triangles are small";
  // Brute force: which triangles cover each centre, and the nearest one not kept.
  int host_pixels = 0;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const float px = x + 0.5f, py = y + 0.5f;
      float nearest = std::numeric_limits<float>::infinity();
      bool covered_by_host_triangle = false;
      for (size_t t = 0; t < screen.size(); ++t) {
        const auto& p = screen[t];
        auto edge = [&](int i, int j) {
          return (p[j][0] - p[i][0]) * (py - p[i][1]) - (p[j][1] - p[i][1]) * (px - p[i][0]);
        };
        const float area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if (area == 0.0f) continue;
        const float la = edge(1, 2) / area, lb = edge(2, 0) / area, lc = edge(0, 1) / area;
        if (la < 0 || lb < 0 || lc < 0) continue;
        if (is_kept[t]) continue;  // the device draws it
        covered_by_host_triangle = true;
        nearest = std::min(nearest, 1.0f / (la / depths[t][0] + lb / depths[t][1] + lc / depths[t][2]));
      }
      const uint32_t id = ids[y * kW + x];
      EXPECT_EQ(id != 0, covered_by_host_triangle) << x << "," << y;
      if (id == 0) continue;
      ++host_pixels;
      EXPECT_FALSE(is_kept[id - 1]);
      EXPECT_NEAR(zbuf[y * kW + x], nearest, 1e-4f * nearest) << x << "," << y;
    }
  EXPECT_GT(host_pixels, 100);
}

}  // namespace
}  // namespace a3d::render
