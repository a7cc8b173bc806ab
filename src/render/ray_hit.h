// Where the ray through a pixel centre meets a triangle, in camera space: the one definition of
// "which surface is nearer at this pixel" that both the host's small-triangle raster (for
// near-ties) and the resolve (host pixels against device pixels) decide by, so that the two
// never disagree.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <Eigen/Core>

namespace a3d::render {

// Camera-space point of skinned vertex i (position vec4 + normal vec4 per vertex).
inline Eigen::Vector3f camera_point(const Eigen::Matrix3f& R, const Eigen::Vector3f& T, const float* skinned,
                                    uint32_t i) {
  return R * Eigen::Map<const Eigen::Vector3f>(skinned + 8 * size_t{i}) + T;
}

// Direction from the camera centre through the centre of pixel (x, y) (camera.h convention).
inline Eigen::Vector3f pixel_ray(int x, int y, int width, int height, float tan_half_x, float tan_half_y) {
  return {((x + 0.5f) / width * 2.0f - 1.0f) * tan_half_x, -((y + 0.5f) / height * 2.0f - 1.0f) * tan_half_y, -1.0f};
}

struct RayHit {
  float b1 = 0, b2 = 0;   // barycentrics of corners 1 and 2, clamped onto the triangle
  Eigen::Vector3f point;  // camera space; nearer = larger z (the camera looks down −z)
};

// The rasteriser's fixed-point snapping can put a covered centre a hair outside the exact
// triangle; the barycentrics are clamped so that the named surface point is always on it.
inline RayHit ray_hit(const Eigen::Vector3f& c0, const Eigen::Vector3f& c1, const Eigen::Vector3f& c2,
                      const Eigen::Vector3f& d) {
  RayHit h;
  const Eigen::Vector3f e1 = c1 - c0, e2 = c2 - c0, pv = d.cross(e2);
  const float det = e1.dot(pv);
  if (std::abs(det) > 1e-30f) {
    const float inv = 1.0f / det;
    const Eigen::Vector3f tv = -c0;
    h.b1 = tv.dot(pv) * inv;
    h.b2 = d.dot(tv.cross(e1)) * inv;
  }
  h.b1 = std::clamp(h.b1, 0.0f, 1.0f);
  h.b2 = std::clamp(h.b2, 0.0f, 1.0f - h.b1);
  h.point = (1.0f - h.b1 - h.b2) * c0 + h.b1 * c1 + h.b2 * c2;
  return h;
}

// Whether triangle `a` hit at `ha` is the visible one against `b` at `hb`: nearer, and on an
// exact tie the earlier triangle, as the device's depth test (less) keeps the first drawn.
inline bool nearer_hit(const RayHit& ha, uint32_t a, const RayHit& hb, uint32_t b) {
  return ha.point.z() > hb.point.z() || (ha.point.z() == hb.point.z() && a < b);
}

}  // namespace a3d::render
