#include "render/triangle_cull.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <unordered_map>
#include <utility>

#if defined(__SSE__) || defined(__x86_64__)
#include <xmmintrin.h>
#endif

#include <Eigen/Geometry>

#include "render/ray_hit.h"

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

// What the small-triangle raster needs besides the triangle's own corners.
struct RasterContext {
  const SmallTriangleTarget* target;
  const float* skinned;
  const uint32_t* indices;
  Eigen::Matrix3f R;
  Eigen::Vector3f T;
  float tan_half_x, tan_half_y;
  int width, height;
  float cx, cy, inv_sx, inv_sy;  // window centre; camera-plane units per pixel
};

// Camera-space point of a corner from its window position and depth (the inverse of the cull's
// projection), for the depth plane.
inline Eigen::Vector3f unproject(const float* p, const RasterContext& r) {
  return {(p[0] - r.cx) * r.inv_sx * p[2], -(p[1] - r.cy) * r.inv_sy * p[2], -p[2]};
}

// Depths closer than this (relative) are decided by the exact ray–triangle depth of ray_hit.h,
// the resolve's own rule, so that host-against-host and host-against-device choices agree; the
// plane depth below is far more accurate than this everywhere else.
constexpr float kNearTie = 1e-3f;

// Rasterises small triangle t (window x, y, linear depth per corner) into the target at the
// covered pixel centres of [kx0, kx1] × [ky0, ky1] (a superset of its pixels, inside the image),
// deciding coverage as lavapipe does (see SmallTriangleTarget).
inline void raster_small(const float* a, const float* b, const float* c, int kx0, int kx1, int ky0, int ky1,
                         uint32_t t, const RasterContext& r) {
  int64_t X[3] = {snap_to_subpixel(a[0]), snap_to_subpixel(b[0]), snap_to_subpixel(c[0])};
  int64_t Y[3] = {snap_to_subpixel(a[1]), snap_to_subpixel(b[1]), snap_to_subpixel(c[1])};
  const int64_t snapped_area = (X[0] - X[1]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[0] - Y[1]);
  if (snapped_area == 0) return;
  if (snapped_area < 0) {  // the other winding: the same triangle with two corners swapped
    std::swap(X[1], X[2]);
    std::swap(Y[1], Y[2]);
  }
  // lavapipe's pixel box: centres from the lowest corner (inclusive) to below the highest
  // (exclusive), which the top-left rule would exclude anyway.
  constexpr int kOrder = 8;
  kx0 = std::max<int>(kx0, static_cast<int>(std::min({X[0], X[1], X[2]}) >> kOrder));
  kx1 = std::min<int>(kx1, static_cast<int>((std::max({X[0], X[1], X[2]}) - 1) >> kOrder));
  ky0 = std::max<int>(ky0, static_cast<int>(std::min({Y[0], Y[1], Y[2]}) >> kOrder));
  ky1 = std::min<int>(ky1, static_cast<int>((std::max({Y[0], Y[1], Y[2]}) - 1) >> kOrder));
  // Edge i runs from corner i to corner i + 1; with this winding its function is positive inside.
  // A centre on the edge counts when the edge is a left edge (y increasing along it) or a
  // horizontal top edge (x decreasing): the bias turns "> 0" into ">= 0" there.
  int64_t dx[3], dy[3], e0[3];
  for (int i = 0; i < 3; ++i) {
    const int j = (i + 1) % 3;
    dy[i] = Y[i] - Y[j];
    dx[i] = X[i] - X[j];
    const bool top_left = dy[i] < 0 || (dy[i] == 0 && dx[i] > 0);
    // Value at the centre of pixel (kx0, ky0): dy·(X_i − px) − dx·(Y_i − py).
    e0[i] = dy[i] * (X[i] - (int64_t{kx0} << kOrder)) - dx[i] * (Y[i] - (int64_t{ky0} << kOrder)) + top_left;
  }
  // Depth along a pixel's ray from the triangle's camera-space plane n·p = k: k / (n·ray), set
  // up at the first covered centre (most candidates of tiny triangles are not covered).
  bool plane_ready = false;
  float k = 0, ax = 0, ay = 0, nz = 0, far_corner = 0;
  const SmallTriangleTarget& target = *r.target;
  const int64_t step_x[3] = {-(dy[0] << kOrder), -(dy[1] << kOrder), -(dy[2] << kOrder)};
  const int64_t step_y[3] = {dx[0] << kOrder, dx[1] << kOrder, dx[2] << kOrder};
  for (int y = ky0; y <= ky1; ++y) {
    int64_t e[3];
    for (int i = 0; i < 3; ++i) e[i] = e0[i] + step_y[i] * (y - ky0);
    for (int x = kx0; x <= kx1; ++x, e[0] += step_x[0], e[1] += step_x[1], e[2] += step_x[2]) {
      if (e[0] <= 0 || e[1] <= 0 || e[2] <= 0) continue;
      if (!plane_ready) {
        const Eigen::Vector3f ca = unproject(a, r), cb = unproject(b, r), cc = unproject(c, r);
        const Eigen::Vector3f n = (cb - ca).cross(cc - ca);
        k = n.dot(ca);
        ax = n.x() * r.inv_sx;
        ay = -n.y() * r.inv_sy;
        nz = n.z();
        far_corner = max3(a[2], b[2], c[2]);
        plane_ready = true;
      }
      float z = k / (ax * (x + 0.5f - r.cx) + ay * (y + 0.5f - r.cy) - nz);
      if (!(z > 0.0f && z <= far_corner * 2.0f)) z = far_corner;  // seen edge-on
      const size_t p = static_cast<size_t>(y) * r.width + x;
      const uint32_t other = target.ids[p];
      if (other != 0 && std::abs(z - target.depth[p]) <= kNearTie * z) {
        const Eigen::Vector3f d = pixel_ray(x, y, r.width, r.height, r.tan_half_x, r.tan_half_y);
        auto hit = [&](uint32_t tri) {
          const uint32_t* v = r.indices + 3 * size_t{tri};
          return ray_hit(camera_point(r.R, r.T, r.skinned, v[0]), camera_point(r.R, r.T, r.skinned, v[1]),
                         camera_point(r.R, r.T, r.skinned, v[2]), d);
        };
        if (!nearer_hit(hit(t), t, hit(other - 1), other - 1)) continue;
      } else if (!(z < target.depth[p])) {
        continue;
      }
      target.depth[p] = z;
      target.ids[p] = t + 1;
    }
  }
}

}  // namespace

int32_t snap_to_subpixel(float v) {
  const float scaled = (v - 0.5f) * 256.0f;
#if defined(__SSE__) || defined(__x86_64__)
  return _mm_cvtss_si32(_mm_set_ss(scaled));  // the current rounding mode: nearest, ties to even
#else
  return static_cast<int32_t>(std::lrintf(scaled));
#endif
}

void cull_triangles(const float* skinned, size_t vertex_count, const uint32_t* indices, size_t triangle_count,
                    const CullView& v, CullScratch& scratch, KeptTriangles& kept, const SmallTriangleTarget* small) {
  // Pixel coordinates as in camera.h: u = (x_ndc + 1)·W/2, v = (y_ndc + 1)·H/2 with y down.
  const Eigen::Matrix3f R = v.camera_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3f T = v.camera_from_world.topRightCorner<3, 1>();
  const float sx = 0.5f * v.width / v.tan_half_x, sy = 0.5f * v.height / v.tan_half_y;
  const float cx = 0.5f * v.width, cy = 0.5f * v.height;
  // camera.h's projection remapped to Vulkan's depth range: z_ndc = depth_a / d + depth_b.
  const float n = v.near_plane, f = v.far_plane;
  const float p22 = -(f + n) / (f - n), p23 = -2.0f * f * n / (f - n);
  const float depth_a = 0.5f * p23, depth_b = 0.5f - 0.5f * p22;
  // The bounding boxes below are clamped to [−1, size + 1]: every decision (empty range of pixel
  // centres, off-image, single candidate centre) is the same for a clamped box, and the clamp
  // keeps the cheap floor in range.
  const float lo = -1.0f, hi_x = static_cast<float>(v.width) + 1.0f, hi_y = static_cast<float>(v.height) + 1.0f;
  scratch.screen.resize(3 * vertex_count);
  float* s = scratch.screen.data();
  float min_depth = std::numeric_limits<float>::infinity();
  for (size_t i = 0; i < vertex_count; ++i) {
    const Eigen::Vector3f c = camera_point(R, T, skinned, static_cast<uint32_t>(i));
    const float z = -c.z();
    const float inv = z > 0.0f ? 1.0f / z : 0.0f;
    s[3 * i] = cx + sx * c.x() * inv;
    s[3 * i + 1] = cy - sy * c.y() * inv;
    s[3 * i + 2] = z;
    min_depth = std::min(min_depth, z);
  }
  // Window coordinates whose 1/256 px fixed point fits comfortably in 32 bits.
  constexpr float kSnappable = float(1 << 22);
  // Margin (pixels) for the rasteriser's snapping of vertices to 1/256 px: generous.
  constexpr float kMargin = 1.0f / 64.0f;
  const float near = v.near_plane * 1.0001f;
  const float max_x = static_cast<float>(v.width) - 0.5f, max_y = static_cast<float>(v.height) - 0.5f;
  // A corner off the image (or within the margin of its border) makes lavapipe clip the
  // triangle, which moves vertices (it has no guard band): such triangles stay with the device.
  const float image_w = static_cast<float>(v.width), image_h = static_cast<float>(v.height);
  // The device's position of vertex i: divided and snapped when beyond the near plane, else clip
  // coordinates (camera.h's projection with Vulkan's depth range).
  const float inv_half_w = 2.0f / v.width, inv_half_h = 2.0f / v.height;
  auto ndc_depth = [&](float d) { return depth_a / d + depth_b; };
  // Beyond the near plane (checked by the caller) the NDC depth is above 0; below 1 for sure up to
  // half the far plane, else computed as the device will receive it.
  const float surely_inside_far = 0.5f * f;
  auto inside_depth_range = [&](const float* a, const float* b, const float* c) {
    const float d = max3(a[2], b[2], c[2]);
    return d < surely_inside_far || (ndc_depth(a[2]) < 1.0f && ndc_depth(b[2]) < 1.0f && ndc_depth(c[2]) < 1.0f);
  };
  auto device_vertex = [&](uint32_t i) -> DeviceVertex {
    const float* p = s + 3 * size_t{i};
    if (p[2] > near) {
      // x_ndc such that the viewport transform x_ndc·W/2 + W/2 lands on the snapped position.
      // Far off the image (only on triangles the device clips) snapping would overflow and
      // matters to no one.
      const bool snappable = std::abs(p[0]) < kSnappable && std::abs(p[1]) < kSnappable;
      const float wx = snappable ? static_cast<float>(snap_to_subpixel(p[0])) * (1.0f / 256.0f) + 0.5f : p[0];
      const float wy = snappable ? static_cast<float>(snap_to_subpixel(p[1])) * (1.0f / 256.0f) + 0.5f : p[1];
      return {wx * inv_half_w - 1.0f, wy * inv_half_h - 1.0f, ndc_depth(p[2]), 1.0f};
    }
    const Eigen::Vector3f c = camera_point(R, T, skinned, i);
    return {c.x() / v.tan_half_x, -c.y() / v.tan_half_y, 0.5f * (p22 * c.z() + p23) - 0.5f * c.z(), -c.z()};
  };
  // Screen y points down, so a face wound counter-clockwise as seen from the camera has negative
  // area here; `back` is the sign of a back face's area.
  const bool backs_hidden = min_depth > near;
  const int8_t* per_triangle = backs_hidden ? v.triangle_winding : nullptr;
  const float max_small = small ? static_cast<float>(small->max_centres) : 0.0f;
  const RasterContext raster{small, skinned, indices, R, T, v.tan_half_x, v.tan_half_y, v.width, v.height,
                             cx, cy, 1.0f / sx, 1.0f / sy};
  uint32_t* out = kept.reset(triangle_count);
  std::vector<DeviceVertex>& device = kept.vertices();
  size_t count = 0;
  for (size_t t = 0; t < triangle_count; ++t) {
    const uint32_t i0 = indices[3 * t], i1 = indices[3 * t + 1], i2 = indices[3 * t + 2];
    const float *a = s + 3 * size_t{i0}, *b = s + 3 * size_t{i1}, *c = s + 3 * size_t{i2};
    bool keep = true;
    if (a[2] > near && b[2] > near && c[2] > near) {
      const float back = per_triangle ? static_cast<float>(per_triangle[t]) : 0.0f;
      const float area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
      // Back faces and flat triangles first: on a closed mesh that is half of them, before
      // any bounding-box work.
      if (area == 0.0f || area * back > 0.0f) continue;
      const float bx0 = min3(a[0], b[0], c[0]) - kMargin, bx1 = max3(a[0], b[0], c[0]) + kMargin;
      const float by0 = min3(a[1], b[1], c[1]) - kMargin, by1 = max3(a[1], b[1], c[1]) + kMargin;
      const float x0 = std::clamp(bx0, lo, hi_x), x1 = std::clamp(bx1, lo, hi_x);
      const float y0 = std::clamp(by0, lo, hi_y), y1 = std::clamp(by1, lo, hi_y);
      // Pixel centres k + 0.5 inside [x0, x1]: k from ceil(x0 − 0.5) to floor(x1 − 0.5).
      const float kx0 = ceil_small(x0 - 0.5f), kx1 = floor_small(x1 - 0.5f);
      const float ky0 = ceil_small(y0 - 0.5f), ky1 = floor_small(y1 - 0.5f);
      // One candidate centre: it cannot be covered when it lies outside an edge by more than
      // the margin (snapping moves corners by at most 1/512 px). Most tiny triangles end here.
      auto single_centre_outside = [&] {
        const float px = kx0 + 0.5f, py = ky0 + 0.5f;
        const float sign = area > 0.0f ? 1.0f : -1.0f;
        auto outside = [&](const float* p, const float* q) {
          const float ex = q[0] - p[0], ey = q[1] - p[1];
          const float e = sign * (ex * (py - p[1]) - ey * (px - p[0]));
          return e < -kMargin * (std::abs(ex) + std::abs(ey));
        };
        return outside(a, b) || outside(b, c) || outside(c, a);
      };
      if (kx0 > kx1 || ky0 > ky1 || kx1 < 0.0f || ky1 < 0.0f || kx0 > max_x || ky0 > max_y) {
        keep = false;
      } else if (kx0 == kx1 && ky0 == ky1 && single_centre_outside()) {
        keep = false;
      } else if (small && (kx1 - kx0 + 1.0f) * (ky1 - ky0 + 1.0f) <= max_small && bx0 > 0.0f && by0 > 0.0f &&
                 bx1 < image_w && by1 < image_h && inside_depth_range(a, b, c)) {
        raster_small(a, b, c, static_cast<int>(kx0), static_cast<int>(kx1), static_cast<int>(ky0),
                     static_cast<int>(ky1), static_cast<uint32_t>(t), raster);
        keep = false;
      }
    }
    if (!keep) continue;
    out[count++] = static_cast<uint32_t>(t);
    device.push_back(device_vertex(i0));
    device.push_back(device_vertex(i1));
    device.push_back(device_vertex(i2));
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
