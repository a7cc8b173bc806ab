#include "keypoints/lifting.h"

#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include "core/error.h"

namespace a3d::keypoints {
namespace {

// The world-space ray through a pixel position, with camera.h's projection inverted.
struct Ray {
  Eigen::Vector3f origin, direction;
};

Ray pixel_ray(const render::Camera& camera, const Eigen::Vector2f& px) {
  const float t = static_cast<float>(camera.tan_half_fov());
  const float aspect = static_cast<float>(camera.width) / static_cast<float>(camera.height);
  const float xn = 2.0f * px.x() / static_cast<float>(camera.width) - 1.0f;
  const float yn = 2.0f * px.y() / static_cast<float>(camera.height) - 1.0f;
  const Eigen::Vector3f d_cam(xn * t * aspect, -yn * t, -1.0f);
  const Eigen::Matrix3f r = camera.world_to_camera.topLeftCorner<3, 3>();
  return {camera.position(), (r.transpose() * d_cam).normalized()};
}

// Möller–Trumbore: barycentrics (b1, b2) of the ray's hit with the triangle's plane.
std::optional<Eigen::Vector2f> intersect(const Ray& ray, const Eigen::Vector3f& v0,
                                         const Eigen::Vector3f& v1, const Eigen::Vector3f& v2) {
  const Eigen::Vector3f e1 = v1 - v0, e2 = v2 - v0;
  const Eigen::Vector3f p = ray.direction.cross(e2);
  const float det = e1.dot(p);
  if (std::abs(det) < 1e-12f) return std::nullopt;
  const Eigen::Vector3f s = ray.origin - v0;
  const float b1 = s.dot(p) / det;
  const Eigen::Vector3f q = s.cross(e1);
  const float b2 = ray.direction.dot(q) / det;
  return Eigen::Vector2f(b1, b2);
}

bool inside_triangle(const Eigen::Vector2f& b, float eps) {
  return b.x() >= -eps && b.y() >= -eps && b.x() + b.y() <= 1.0f + eps;
}

int id_at(const cv::Mat& ids, int x, int y) { return ids.at<int32_t>(y, x); }
bool foreground(const cv::Mat& ids, int x, int y) { return id_at(ids, x, y) >= 0; }

}  // namespace

Eigen::Vector3f surface_position(const SourceGeometry& g, const asset::SurfacePoint& sp) {
  const size_t tri = sp.triangle;
  if (3 * tri + 2 >= g.indices.size())
    invalid_argument("surface point names triangle {} but the mesh has {}", tri, g.indices.size() / 3);
  const uint32_t i0 = g.indices[3 * tri], i1 = g.indices[3 * tri + 1], i2 = g.indices[3 * tri + 2];
  if (i0 >= g.vertices.size() || i1 >= g.vertices.size() || i2 >= g.vertices.size())
    invalid_argument("triangle {} indexes a vertex beyond the {} vertices", tri, g.vertices.size());
  return (1.0f - sp.b1 - sp.b2) * g.vertices[i0] + sp.b1 * g.vertices[i1] + sp.b2 * g.vertices[i2];
}

std::optional<Eigen::Vector2i> nearest_foreground_pixel(const cv::Mat& ids, const Eigen::Vector2f& px,
                                                        float radius) {
  const int cx = static_cast<int>(std::floor(px.x())), cy = static_cast<int>(std::floor(px.y()));
  if (cx >= 0 && cy >= 0 && cx < ids.cols && cy < ids.rows && foreground(ids, cx, cy))
    return Eigen::Vector2i(cx, cy);
  const int r = static_cast<int>(std::ceil(radius)) + 1;
  float best = std::numeric_limits<float>::infinity();
  std::optional<Eigen::Vector2i> found;
  for (int y = std::max(0, cy - r); y <= std::min(ids.rows - 1, cy + r); ++y) {
    for (int x = std::max(0, cx - r); x <= std::min(ids.cols - 1, cx + r); ++x) {
      if (!foreground(ids, x, y)) continue;
      const float d = (Eigen::Vector2f(x + 0.5f, y + 0.5f) - px).norm();
      if (d <= radius && d < best) {
        best = d;
        found = Eigen::Vector2i(x, y);
      }
    }
  }
  return found;
}

std::optional<LiftedPoint> lift_to_surface(const SourceView& view, const SourceGeometry& geometry,
                                           const Eigen::Vector2f& q, const LiftOptions& options) {
  if (!std::isfinite(q.x()) || !std::isfinite(q.y())) return std::nullopt;
  const float radius = options.snap_radius_px * static_cast<float>(view.triangle_ids.cols) / 256.0f;
  const auto pixel = nearest_foreground_pixel(view.triangle_ids, q, radius);
  if (!pixel) return std::nullopt;
  const int x = pixel->x(), y = pixel->y();
  const Eigen::Vector2f centre(x + 0.5f, y + 0.5f);
  const bool on_pixel = std::floor(q.x()) == x && std::floor(q.y()) == y;

  LiftedPoint out;
  out.surface.triangle = static_cast<uint32_t>(id_at(view.triangle_ids, x, y));
  const cv::Vec2f b = view.barycentrics.at<cv::Vec2f>(y, x);
  out.surface.b1 = b[0];
  out.surface.b2 = b[1];
  out.source_px = centre;
  out.snap_distance_px = on_pixel ? 0.0f : (centre - q).norm();
  if (geometry.empty() || !options.refine_on_ray) {
    // Without geometry the pixel-centre values are the anchor; a keypoint inside the pixel is
    // within half a pixel diagonal of it.
    return out;
  }

  const size_t tri = out.surface.triangle;
  if (3 * tri + 2 >= geometry.indices.size())
    invalid_argument("id buffer names triangle {} but the geometry has {} triangles", tri,
                     geometry.indices.size() / 3);
  const Eigen::Vector3f& v0 = geometry.vertices[geometry.indices[3 * tri]];
  const Eigen::Vector3f& v1 = geometry.vertices[geometry.indices[3 * tri + 1]];
  const Eigen::Vector3f& v2 = geometry.vertices[geometry.indices[3 * tri + 2]];

  // Degenerate anchors move erratically under small pose changes (docs/keypoints.md, "Lifting").
  const Eigen::Vector2f p0 = view.camera.project(v0), p1 = view.camera.project(v1),
                        p2 = view.camera.project(v2);
  const float area = 0.5f * std::abs((p1 - p0).x() * (p2 - p0).y() - (p1 - p0).y() * (p2 - p0).x());
  if (area < options.min_screen_area_px2) return std::nullopt;
  const Eigen::Vector3f normal = (v1 - v0).cross(v2 - v0).normalized();
  const Eigen::Vector2f aim = on_pixel ? q : centre;
  const Ray ray = pixel_ray(view.camera, aim);
  if (std::abs(normal.dot(ray.direction)) < options.min_facing) return std::nullopt;

  if (const auto hit = intersect(ray, v0, v1, v2); hit && inside_triangle(*hit, 1e-4f)) {
    out.surface.b1 = hit->x();
    out.surface.b2 = hit->y();
    out.source_px = aim;
  }
  return out;
}

Correspondence make_correspondence(const LiftedPoint& lifted, const Eigen::Vector2f& target_px,
                                   float confidence) {
  Correspondence c;
  c.surface = lifted.surface;
  c.source_px = lifted.source_px;
  c.snap_distance_px = lifted.snap_distance_px;
  c.target_px = target_px;
  c.confidence = confidence;
  return c;
}

}  // namespace a3d::keypoints
