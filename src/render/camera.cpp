#include "render/camera.h"

#include <cmath>

#include <Eigen/Geometry>

#include "asset/pose.h"
#include "core/error.h"

namespace a3d::render {
namespace {
constexpr double kPi = 3.14159265358979323846;
double radians(double deg) { return deg * kPi / 180.0; }
}  // namespace

Eigen::Matrix4f Framing::matrix() const {
  Eigen::Matrix4f m = Eigen::Matrix4f::Identity();
  m.topLeftCorner<3, 3>() *= scale;
  m.topRightCorner<3, 1>() = offset;
  return m;
}

Framing Framing::unit_cube(const asset::Bounds& b) {
  const float side = b.size().maxCoeff();
  if (!(side > 0.0f) || !std::isfinite(side))
    invalid_argument("cannot frame an asset whose bounding box has size {}", side);
  Framing f;
  f.scale = 1.0f / side;
  f.offset = -f.scale * b.center();
  return f;
}

Framing rest_framing(const asset::Asset& asset) {
  return Framing::unit_cube(asset::bounds(asset::posed_vertices(asset, asset::rest_pose(asset.tree))));
}

Eigen::Vector3f Camera::position() const {
  const Eigen::Matrix3f r = world_to_camera.topLeftCorner<3, 3>();
  return -r.transpose() * world_to_camera.topRightCorner<3, 1>();
}

Eigen::Vector3f Camera::to_camera(const Eigen::Vector3f& p) const {
  return world_to_camera.topLeftCorner<3, 3>() * p + world_to_camera.topRightCorner<3, 1>();
}

double Camera::tan_half_fov() const { return std::tan(radians(fov_y_deg) / 2.0); }

float Camera::focal_px() const { return static_cast<float>(height / (2.0 * tan_half_fov())); }

Eigen::Matrix4f Camera::projection() const {
  const float t = static_cast<float>(tan_half_fov());
  const float aspect = static_cast<float>(width) / static_cast<float>(height);
  const float n = near_plane, f = far_plane;
  Eigen::Matrix4f p = Eigen::Matrix4f::Zero();
  p(0, 0) = 1.0f / (t * aspect);
  p(1, 1) = -1.0f / t;  // y-down NDC: image rows grow downwards
  p(2, 2) = -(f + n) / (f - n);
  p(2, 3) = -2.0f * f * n / (f - n);
  p(3, 2) = -1.0f;
  return p;
}

Eigen::Vector2f Camera::project(const Eigen::Vector3f& world) const {
  const Eigen::Vector3f c = to_camera(world);
  const float t = static_cast<float>(tan_half_fov());
  const float aspect = static_cast<float>(width) / static_cast<float>(height);
  const float xn = c.x() / (-c.z() * t * aspect);
  const float yn = -c.y() / (-c.z() * t);
  return {(xn + 1.0f) * 0.5f * width, (yn + 1.0f) * 0.5f * height};
}

std::array<float, 16> mvdream_camera_vector(float elevation_deg, float azimuth_deg) {
  const double a = radians(azimuth_deg), e = radians(elevation_deg);
  const double ca = std::cos(a), sa = std::sin(a), ce = std::cos(e), se = std::sin(e);
  // Closed form of docs/cameras.md, "MVDream camera vector" (Blender world, unit translation).
  const double m[16] = {ca, -sa * se, ce * sa, ce * sa, sa, ca * se, -ce * ca, -ce * ca,
                        0,  ce,       se,      se,      0,  0,       0,        1};
  std::array<float, 16> out;
  for (int i = 0; i < 16; ++i) out[i] = static_cast<float>(m[i]);
  return out;
}

std::array<float, 16> mvdream_camera_vector(const Camera& camera) {
  // Camera-to-world in the glTF Y-up world, translation normalised, then (x, y, z) → (x, −z, y).
  Eigen::Matrix4d c2w = camera.world_to_camera.cast<double>().inverse();
  Eigen::Vector3d t = c2w.topRightCorner<3, 1>();
  c2w.topRightCorner<3, 1>() = t / (t.norm() + 1e-8);
  Eigen::Matrix4d blender;
  blender << 1, 0, 0, 0, 0, 0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1;
  const Eigen::Matrix4d m = blender * c2w;
  std::array<float, 16> out;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[r * 4 + c] = static_cast<float>(m(r, c));
  return out;
}

Camera orbit_camera(float elevation_deg, float azimuth_deg, float distance, float fov_y_deg,
                    int width, int height) {
  const double a = radians(azimuth_deg), e = radians(elevation_deg);
  const double ca = std::cos(a), sa = std::sin(a), ce = std::cos(e), se = std::sin(e);
  const Eigen::Vector3d right(ca, 0, -sa);
  const Eigen::Vector3d up(-sa * se, ce, -ca * se);
  const Eigen::Vector3d back(ce * sa, se, ce * ca);
  Camera cam;
  Eigen::Matrix4d w2c = Eigen::Matrix4d::Identity();
  w2c.row(0).head<3>() = right;
  w2c.row(1).head<3>() = up;
  w2c.row(2).head<3>() = back;
  w2c(2, 3) = -distance;  // −R·(d·back) = (0, 0, −d)
  cam.world_to_camera = w2c.cast<float>();
  cam.fov_y_deg = fov_y_deg;
  cam.width = width;
  cam.height = height;
  cam.conditioning = mvdream_camera_vector(elevation_deg, azimuth_deg);
  return cam;
}

std::vector<Camera> orbit_cameras(const OrbitSpec& s, int max_size) {
  if (s.azimuths_deg.empty()) invalid_argument("orbit cameras: no views requested");
  if (s.width <= 0 || s.height <= 0 || s.width > max_size || s.height > max_size)
    invalid_argument("orbit cameras: image size {}x{} outside 1..{}", s.width, s.height, max_size);
  if (!std::isfinite(s.elevation_deg) || std::abs(s.elevation_deg) >= 90.0f)
    invalid_argument("orbit cameras: elevation {} must be finite and within (-90, 90) degrees",
                     s.elevation_deg);
  if (!std::isfinite(s.distance) || s.distance <= 0.0f)
    invalid_argument("orbit cameras: distance {} must be finite and positive", s.distance);
  if (!std::isfinite(s.fov_y_deg) || s.fov_y_deg <= 0.0f || s.fov_y_deg >= 180.0f)
    invalid_argument("orbit cameras: field of view {} must be within (0, 180) degrees", s.fov_y_deg);
  std::vector<Camera> cams;
  for (size_t i = 0; i < s.azimuths_deg.size(); ++i) {
    if (!std::isfinite(s.azimuths_deg[i]))
      invalid_argument("orbit cameras: azimuth of view {} is not finite", i);
    cams.push_back(orbit_camera(s.elevation_deg, s.azimuths_deg[i], s.distance, s.fov_y_deg,
                                s.width, s.height));
  }
  return cams;
}

std::vector<Camera> reference_views(int views, int size) {
  if (views <= 0 || views > 64) invalid_argument("reference views: view count {} outside 1..64", views);
  OrbitSpec spec;
  spec.width = spec.height = size;
  std::vector<float> mv_azimuths;
  for (int v = 0; v < views; ++v) {
    const float az = 135.0f + 360.0f * static_cast<float>(v) / static_cast<float>(views);
    mv_azimuths.push_back(az);
    spec.azimuths_deg.push_back(std::fmod(180.0f - az + 720.0f, 360.0f));
  }
  std::vector<Camera> cams = orbit_cameras(spec);
  for (int v = 0; v < views; ++v) cams[v].conditioning = mvdream_camera_vector(15.0f, mv_azimuths[v]);
  return cams;
}

}  // namespace a3d::render
