// Cameras: the one source of truth for the view/projection used by the rasteriser and the solver
// and for the 16-float camera vector the MVDream UNet is conditioned on.
//
// World frame: glTF's, Y up. Camera frame: OpenGL (x right, y up, looking down −z). Pixels:
// continuous coordinates with (0,0) at the top-left corner of the top-left pixel and rows growing
// downwards; pixel (i, j) covers [i, i+1) × [j, j+1), its centre is (i + 0.5, j + 0.5). This is
// docs/cameras.md's ("Projection and pixels") u = (x_ndc + 1)·W/2, v = (y_ndc + 1)·H/2 with a
// y-down NDC.
#pragma once

#include <array>
#include <vector>

#include <Eigen/Core>

#include "asset/model.h"

namespace a3d::render {

// The reference camera (MVDream's training views): distance from the origin of the unit cube and
// vertical field of view. Every default camera (reference_views, orbit specs, the server's view
// sets, the tools, correspondence files without a lens) uses these two numbers.
inline constexpr float kReferenceDistance = 2.5f;
inline constexpr float kReferenceFovYDeg = 28.84f;

// The similarity that puts an asset into the unit cube the cameras look at (docs/cameras.md,
// "Framing"): s = 1 / longest bounding-box side of the rest pose, centre moved to the origin.
struct Framing {
  float scale = 1.0f;
  Eigen::Vector3f offset = Eigen::Vector3f::Zero();  // applied after scaling
  Eigen::Vector3f apply(const Eigen::Vector3f& p) const { return scale * p + offset; }
  Eigen::Matrix4f matrix() const;
  static Framing unit_cube(const asset::Bounds& rest_bounds);
};

// The unit-cube framing of an asset's rest pose: the one placement every stage renders, lifts,
// matches and solves under (render and solve must agree on it, or a pixel means another place).
Framing rest_framing(const asset::Asset& asset);

struct Camera {
  Eigen::Matrix4f world_to_camera = Eigen::Matrix4f::Identity();
  float fov_y_deg = kReferenceFovYDeg;  // vertical field of view
  float near_plane = 0.1f, far_plane = 1000.0f;
  int width = 256, height = 256;
  // The MVDream conditioning vector for this view (docs/cameras.md, "MVDream camera vector"). Set
  // by the view-set builder: by default from this camera's own pose, or from the reference's
  // mirrored pairing.
  std::array<float, 16> conditioning{};

  Eigen::Vector3f position() const;
  Eigen::Vector3f to_camera(const Eigen::Vector3f& world) const;
  // Perspective projection with a y-down NDC (docs/cameras.md, "Projection and pixels"): clip = P ·
  // camera.
  Eigen::Matrix4f projection() const;
  // Pixel coordinates of a world point (see the header comment for the convention).
  Eigen::Vector2f project(const Eigen::Vector3f& world) const;
  // Linear depth along the viewing direction (−z in camera space).
  float depth(const Eigen::Vector3f& world) const { return -to_camera(world).z(); }
  // Focal length in pixels (vertical): f = H / (2·tan(fov/2)).
  float focal_px() const;
  // tan(fov_y / 2): the lens every projection of this camera uses (the device's, the host
  // rasteriser's, lifting's rays, the solve's cost), computed in one place so they agree.
  double tan_half_fov() const;
};

// MVDream's get_camera for one view: Blender-world camera-to-world with unit translation,
// flattened row-major.
std::array<float, 16> mvdream_camera_vector(float elevation_deg, float azimuth_deg);

// The same vector for an arbitrary camera (its own pose, translation normalised), so a camera
// that came from elsewhere can still condition the UNet.
std::array<float, 16> mvdream_camera_vector(const Camera& camera);

// A camera on a sphere around the origin looking at it, MVDream's azimuth/elevation convention:
// position = d·(cos e·sin a, sin e, cos e·cos a): azimuth 0 on +Z, 90° on +X, elevation up.
Camera orbit_camera(float elevation_deg, float azimuth_deg, float distance, float fov_y_deg,
                    int width, int height);

struct OrbitSpec {
  float elevation_deg = 0.0f;
  std::vector<float> azimuths_deg;
  float distance = kReferenceDistance;
  float fov_y_deg = kReferenceFovYDeg;
  int width = 256, height = 256;
};

// Validates the spec (non-empty, finite, positive sizes within `max_size`) and builds the views;
// each camera's conditioning vector is its own pose's.
std::vector<Camera> orbit_cameras(const OrbitSpec& spec, int max_size = 4096);

// The reference's view set for V views (docs/cameras.md, "Reference view set"): MVDream azimuths
// az_v = 135 + 360·v/V at elevation 15° condition the UNet; the solve/render camera of view v sits
// at azimuth φ_v = (180 − az_v) mod 360, elevation 0°, kReferenceDistance, kReferenceFovYDeg.
std::vector<Camera> reference_views(int views, int size);

}  // namespace a3d::render
