// Ground-truth recovery: synthetic correspondences for a known target pose, and the errors of a
// solved pose against it. Used by the solve tests and the recovery benchmark; a small CPU z-buffer
// gives per-view visibility and masks so this needs no GPU/Vulkan.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "asset/model.h"
#include "render/camera.h"
#include "solve/solve.h"

namespace a3d::solve {

// Per-pixel front-most surface of one view (the renderer's id + barycentric buffers, on the CPU).
struct SurfaceBuffer {
  int width = 0, height = 0;
  std::vector<int32_t> triangle;  // −1 = background
  std::vector<float> b1, b2;      // perspective-correct, as asset::SurfacePoint
  std::vector<float> depth;       // −z_camera; +inf on background
  bool foreground(int x, int y) const { return triangle[static_cast<size_t>(y) * width + x] >= 0; }
};

// Rasterises `world_vertices` (indexed by mesh.indices) after `framing` with `camera`, sampling
// every pixel at its centre, both faces.
SurfaceBuffer rasterize(const asset::SkinnedMesh& mesh, const std::vector<Eigen::Vector3f>& world_vertices,
                        const render::Framing& framing, const render::Camera& camera);

struct SyntheticOptions {
  int per_view = 50;               // correspondences per view
  float noise_px = 0;              // Gaussian σ added to every target
  float outlier_fraction = 0;      // this share of targets replaced by random pixels in the target mask
  uint32_t seed = 1;
  float depth_tolerance = 0.02f;   // framed units: how far behind the front surface still counts as visible
};

// Correspondences the real pipeline would produce for a perfect keypoint stage: surface points
// under random foreground pixels of the `start` render, kept where they are also visible in the
// `target` render, with targets = their projection in the target pose (then noise/outliers).
std::vector<ViewObservations> synthesize_correspondences(const asset::Asset& asset,
                                                         const render::Framing& framing,
                                                         const std::vector<render::Camera>& cameras,
                                                         const asset::Pose& start,
                                                         const asset::Pose& target,
                                                         const SyntheticOptions& options);

struct PoseError {
  double mpjpe_pct = 0;        // mean joint position error, % of the rest bounding-box diagonal
  double max_joint_pct = 0;
  double mean_vertex_pct = 0;  // mean vertex error, same unit
  // Only over the joints that skin the triangle of at least one correspondence (needs the views;
  // equals mpjpe_pct when none are given). A joint no point lies on is left where the prior puts
  // it, so no solver can recover it from these correspondences (an IK hoof hidden in every view).
  double mpjpe_observed_pct = 0;
  int joints = 0, observed_joints = 0;
};

// The part of `pose` the solve's model can express (solve.h: a rotation per joint plus a world
// translation per skeleton root): every non-root skin joint keeps its rest translation and scale,
// so a clip that slides or scales bones (quaternius animates shoulder and body translations) gives
// a target that rotation-only posing can actually reach. Other nodes keep `pose`'s transform.
asset::Pose representable_pose(const asset::Asset& asset, const asset::Pose& pose);

// The representable pose whose skin joints lie nearest `pose`'s (least squares over their
// positions, from representable_pose(pose)). Where a clip moves bones by translation,
// dropping the translations (representable_pose) leaves those limbs near rest although the images
// show them moved; this is the closest a rotation-and-root-translation solve can come to the
// frame, so an image-driven solve is measured against it (its distance to `pose` is the floor).
asset::Pose nearest_representable_pose(const asset::Asset& asset, const asset::Pose& pose);

// Joints counted: those that carry skinning weight on some vertex (IK targets, pole targets and
// other helpers are left out: no image can show where they are).
PoseError pose_error(const asset::Asset& asset, const asset::Pose& solved, const asset::Pose& truth,
                     const std::vector<ViewObservations>& views = {});

}  // namespace a3d::solve
