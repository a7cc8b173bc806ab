#include "render/triangle_cull.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <unordered_map>

#include <Eigen/Geometry>

namespace a3d::render {
namespace {

// floor / ceil for values in [−4, 2^23) (the bounding boxes are clamped to that): the build
// targets baseline x86-64 (no SSE4.1 round), where std::floor and std::ceil are library calls,
// four per triangle per view.
inline float floor_small(float v) { return static_cast<float>(static_cast<int>(v + 4.0f) - 4); }
inline float ceil_small(float v) {
  const float f = floor_small(v);
  return f < v ? f + 1.0f : f;
}

inline float min3(float a, float b, float c) { return std::min(a, std::min(b, c)); }
inline float max3(float a, float b, float c) { return std::max(a, std::max(b, c)); }

// Rasterises one small triangle (screen x, y, linear depth per corner) into the target at the
// pixel centres of [kx0, kx1] × [ky0, ky1] (already inside the image).
inline void raster_small(const float* a, const float* b, const float* c, float area, int kx0, int kx1, int ky0,
                         int ky1, uint32_t id, int width, const SmallTriangleTarget& target) {
  const float inv_area = 1.0f / area;
  const float iza = 1.0f / a[2], izb = 1.0f / b[2], izc = 1.0f / c[2];
  for (int y = ky0; y <= ky1; ++y) {
    const float py = y + 0.5f;
    for (int x = kx0; x <= kx1; ++x) {
      const float px = x + 0.5f;
      // Normalised edge functions = screen-space barycentrics of a, b, c (inclusive edges).
      const float la = ((c[0] - b[0]) * (py - b[1]) - (c[1] - b[1]) * (px - b[0])) * inv_area;
      const float lb = ((a[0] - c[0]) * (py - c[1]) - (a[1] - c[1]) * (px - c[0])) * inv_area;
      const float lc = ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])) * inv_area;
      if (la < 0.0f || lb < 0.0f || lc < 0.0f) continue;
      const float z = 1.0f / (la * iza + lb * izb + lc * izc);
      const size_t p = static_cast<size_t>(y) * width + x;
      if (!(z < target.depth[p])) continue;
      target.depth[p] = z;
      target.ids[p] = id;
    }
  }
}

}  // namespace

void cull_triangles(const float* skinned, size_t vertex_count, const uint32_t* indices, size_t triangle_count,
                    const CullView& v, CullScratch& scratch, KeptTriangles& kept, const SmallTriangleTarget* small) {
  // Pixel coordinates as in camera.h: u = (x_ndc + 1)·W/2, v = (y_ndc + 1)·H/2 with y down.
  const Eigen::Matrix3f R = v.camera_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3f T = v.camera_from_world.topRightCorner<3, 1>();
  const float sx = 0.5f * v.width / v.tan_half_x, sy = 0.5f * v.height / v.tan_half_y;
  const float cx = 0.5f * v.width, cy = 0.5f * v.height;
  // The bounding boxes below are clamped to [−1, size + 1]: every decision (empty range of pixel
  // centres, off-image, single candidate centre) is the same for a clamped box, and the clamp
  // keeps the cheap floor in range.
  const float lo = -1.0f, hi_x = static_cast<float>(v.width) + 1.0f, hi_y = static_cast<float>(v.height) + 1.0f;
  scratch.screen.resize(3 * vertex_count);
  float* s = scratch.screen.data();
  float min_depth = std::numeric_limits<float>::infinity();
  for (size_t i = 0; i < vertex_count; ++i) {
    const Eigen::Vector3f c = R * Eigen::Map<const Eigen::Vector3f>(skinned + 8 * i) + T;
    const float z = -c.z();
    const float inv = z > 0.0f ? 1.0f / z : 0.0f;
    s[3 * i] = cx + sx * c.x() * inv;
    s[3 * i + 1] = cy - sy * c.y() * inv;
    s[3 * i + 2] = z;
    min_depth = std::min(min_depth, z);
  }
  // Margin (pixels) for the rasteriser's snapping of vertices to 1/256 px: generous.
  constexpr float kMargin = 1.0f / 64.0f;
  const float near = v.near_plane * 1.0001f;
  const float max_x = static_cast<float>(v.width) - 0.5f, max_y = static_cast<float>(v.height) - 0.5f;
  // Screen y points down, so a face wound counter-clockwise as seen from the camera has negative
  // area here; `back` is the sign of a back face's area.
  const bool backs_hidden = min_depth > near;
  const float back = v.closed_winding != 0 && backs_hidden ? static_cast<float>(v.closed_winding) : 0.0f;
  const int8_t* per_triangle = backs_hidden ? v.triangle_winding : nullptr;
  const bool two_sided = v.triangle_winding != nullptr && !backs_hidden;
  const float max_small = small ? static_cast<float>(small->max_centres) : 0.0f;
  uint32_t* out = kept.reset(triangle_count);
  size_t count = 0;
  for (size_t t = 0; t < triangle_count; ++t) {
    const uint32_t i0 = indices[3 * t], i1 = indices[3 * t + 1], i2 = indices[3 * t + 2];
    const float *a = s + 3 * size_t{i0}, *b = s + 3 * size_t{i1}, *c = s + 3 * size_t{i2};
    bool keep = true;
    const float back_t = per_triangle ? static_cast<float>(per_triangle[t]) : two_sided ? 0.0f : back;
    if (a[2] > near && b[2] > near && c[2] > near) {
      const float area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
      // Back faces and flat triangles first: on a closed mesh that is half of them, before
      // any bounding-box work.
      if (area == 0.0f || area * back_t > 0.0f) {
        out[count] = static_cast<uint32_t>(t);
        continue;
      }
      const float x0 = std::clamp(min3(a[0], b[0], c[0]) - kMargin, lo, hi_x);
      const float x1 = std::clamp(max3(a[0], b[0], c[0]) + kMargin, lo, hi_x);
      const float y0 = std::clamp(min3(a[1], b[1], c[1]) - kMargin, lo, hi_y);
      const float y1 = std::clamp(max3(a[1], b[1], c[1]) + kMargin, lo, hi_y);
      // Pixel centres k + 0.5 inside [x0, x1]: k from ceil(x0 − 0.5) to floor(x1 − 0.5).
      const float kx0 = ceil_small(x0 - 0.5f), kx1 = floor_small(x1 - 0.5f);
      const float ky0 = ceil_small(y0 - 0.5f), ky1 = floor_small(y1 - 0.5f);
      if (kx0 > kx1 || ky0 > ky1 || kx1 < 0.0f || ky1 < 0.0f || kx0 > max_x || ky0 > max_y) {
        keep = false;
      } else if (small && (kx1 - kx0 + 1.0f) * (ky1 - ky0 + 1.0f) <= max_small && a[2] < v.far_plane &&
                 b[2] < v.far_plane && c[2] < v.far_plane) {
        raster_small(a, b, c, area, static_cast<int>(std::max(kx0, 0.0f)), static_cast<int>(std::min(kx1, max_x)),
                     static_cast<int>(std::max(ky0, 0.0f)), static_cast<int>(std::min(ky1, max_y)),
                     static_cast<uint32_t>(t) + 1, v.width, *small);
        keep = false;
      } else if (kx0 == kx1 && ky0 == ky1) {
        // One candidate centre: test it against the edges, widened by the margin.
        const float px = kx0 + 0.5f, py = ky0 + 0.5f;
        const float sign = area > 0.0f ? 1.0f : -1.0f;
        auto outside = [&](const float* p, const float* q) {
          const float ex = q[0] - p[0], ey = q[1] - p[1];
          const float e = sign * (ex * (py - p[1]) - ey * (px - p[0]));
          return e < -kMargin * (std::abs(ex) + std::abs(ey));
        };
        keep = !(outside(a, b) || outside(b, c) || outside(c, a));
      }
    }
    out[count] = static_cast<uint32_t>(t);
    count += keep;
  }
  kept.set_size(count);
}

double signed_volume(const float* skinned, const uint32_t* indices, size_t triangle_count) {
  double volume = 0;
  for (size_t t = 0; t < triangle_count; ++t) {
    auto p = [&](int k) { return Eigen::Map<const Eigen::Vector3f>(skinned + 8 * size_t{indices[3 * t + k]}); };
    volume += static_cast<double>(p(0).dot(p(1).cross(p(2))));
  }
  return volume / 6.0;
}

namespace {

// Vertex → welded vertex, by exact position: glTF splits vertices at uv and normal seams, which
// does not open the surface.
std::vector<uint32_t> weld_by_position(const std::vector<Eigen::Vector3f>& positions) {
  std::unordered_map<uint64_t, std::vector<std::pair<Eigen::Vector3f, uint32_t>>> buckets;
  std::vector<uint32_t> weld(positions.size());
  uint32_t next = 0;
  for (size_t i = 0; i < positions.size(); ++i) {
    const Eigen::Vector3f& p = positions[i];
    const uint64_t h = (uint64_t{std::bit_cast<uint32_t>(p.x())} * 0x9E3779B97F4A7C15ull) ^
                       (uint64_t{std::bit_cast<uint32_t>(p.y())} * 0xC2B2AE3D27D4EB4Full) ^
                       uint64_t{std::bit_cast<uint32_t>(p.z())};
    auto& bucket = buckets[h];
    auto same = std::find_if(bucket.begin(), bucket.end(), [&](const auto& e) { return e.first == p; });
    if (same == bucket.end()) {
      bucket.emplace_back(p, next);
      weld[i] = next++;
    } else {
      weld[i] = same->second;
    }
  }
  return weld;
}

uint32_t find_root(std::vector<uint32_t>& parent, uint32_t x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

}  // namespace

int closed_winding(const std::vector<Eigen::Vector3f>& positions, const std::vector<uint32_t>& indices) {
  const std::vector<uint32_t> weld = weld_by_position(positions);
  // Closed and consistently wound: every directed edge occurs once and its reverse once.
  std::vector<uint64_t> edges;
  edges.reserve(indices.size());
  double volume = 0;
  for (size_t t = 0; t + 2 < indices.size(); t += 3) {
    const uint32_t w[3] = {weld[indices[t]], weld[indices[t + 1]], weld[indices[t + 2]]};
    if (w[0] == w[1] || w[1] == w[2] || w[2] == w[0]) return 0;
    for (int k = 0; k < 3; ++k) edges.push_back(uint64_t{w[k]} << 32 | w[(k + 1) % 3]);
    const Eigen::Vector3d a = positions[indices[t]].cast<double>(), b = positions[indices[t + 1]].cast<double>(),
                          c = positions[indices[t + 2]].cast<double>();
    volume += a.dot(b.cross(c));
  }
  if (edges.empty()) return 0;
  std::sort(edges.begin(), edges.end());
  for (size_t i = 0; i < edges.size(); ++i) {
    if (i > 0 && edges[i] == edges[i - 1]) return 0;
    const uint64_t reverse = edges[i] << 32 | edges[i] >> 32;
    if (!std::binary_search(edges.begin(), edges.end(), reverse)) return 0;
  }
  if (volume == 0.0) return 0;
  return volume > 0.0 ? 1 : -1;
}

ClosedParts closed_parts(const std::vector<Eigen::Vector3f>& positions, const std::vector<uint32_t>& indices) {
  const std::vector<uint32_t> weld = weld_by_position(positions);
  const size_t triangles = indices.size() / 3;
  struct Edge {
    uint64_t key;  // welded from << 32 | welded to
    uint32_t triangle;
  };
  std::vector<Edge> edges;
  edges.reserve(3 * triangles);
  std::vector<uint8_t> bad(triangles, 0);
  for (size_t t = 0; t < triangles; ++t) {
    const uint32_t w[3] = {weld[indices[3 * t]], weld[indices[3 * t + 1]], weld[indices[3 * t + 2]]};
    if (w[0] == w[1] || w[1] == w[2] || w[2] == w[0]) bad[t] = 1;
    for (int k = 0; k < 3; ++k) edges.push_back({uint64_t{w[k]} << 32 | w[(k + 1) % 3], static_cast<uint32_t>(t)});
  }
  std::sort(edges.begin(), edges.end(), [](const Edge& a, const Edge& b) { return a.key < b.key; });
  std::vector<uint32_t> parent(triangles);
  for (uint32_t t = 0; t < triangles; ++t) parent[t] = t;
  for (size_t i = 0; i < edges.size(); ++i) {
    const Edge& e = edges[i];
    const bool repeated = (i > 0 && edges[i - 1].key == e.key) || (i + 1 < edges.size() && edges[i + 1].key == e.key);
    const uint64_t reverse = e.key << 32 | e.key >> 32;
    auto r = std::lower_bound(edges.begin(), edges.end(), reverse, [](const Edge& a, uint64_t k) { return a.key < k; });
    if (repeated || r == edges.end() || r->key != reverse) {
      bad[e.triangle] = 1;
      if (r == edges.end() || r->key != reverse) continue;
    }
    // Joined through this edge (and every other copy of its reverse, when repeated).
    for (; r != edges.end() && r->key == reverse; ++r) {
      const uint32_t a = find_root(parent, e.triangle), b = find_root(parent, r->triangle);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  // A part is closed when none of its triangles is bad.
  std::vector<uint8_t> open_root(triangles, 0);
  for (uint32_t t = 0; t < triangles; ++t)
    if (bad[t]) open_root[find_root(parent, t)] = 1;
  ClosedParts parts;
  parts.part_of_triangle.assign(triangles, ClosedParts::kOpen);
  std::vector<uint32_t> part_of_root(triangles, ClosedParts::kOpen);
  for (uint32_t t = 0; t < triangles; ++t) {
    const uint32_t root = find_root(parent, t);
    if (open_root[root]) continue;
    if (part_of_root[root] == ClosedParts::kOpen) part_of_root[root] = parts.count++;
    parts.part_of_triangle[t] = part_of_root[root];
    ++parts.closed_triangles;
  }
  return parts;
}

void part_windings(const float* skinned, const uint32_t* indices, const ClosedParts& parts,
                   std::vector<double>& volume, std::vector<int8_t>& winding) {
  const size_t triangles = parts.part_of_triangle.size();
  volume.assign(parts.count, 0.0);
  for (size_t t = 0; t < triangles; ++t) {
    const uint32_t part = parts.part_of_triangle[t];
    if (part == ClosedParts::kOpen) continue;
    auto p = [&](int k) { return Eigen::Map<const Eigen::Vector3f>(skinned + 8 * size_t{indices[3 * t + k]}); };
    volume[part] += static_cast<double>(p(0).dot(p(1).cross(p(2))));
  }
  winding.resize(triangles);
  for (size_t t = 0; t < triangles; ++t) {
    const uint32_t part = parts.part_of_triangle[t];
    const double v = part == ClosedParts::kOpen ? 0.0 : volume[part];
    winding[t] = static_cast<int8_t>(v > 0.0 ? 1 : v < 0.0 ? -1 : 0);
  }
}

}  // namespace a3d::render
