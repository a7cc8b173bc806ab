#include "pipeline/evaluation.h"

#include <algorithm>
#include <cmath>

#include "asset/animation.h"
#include "asset/pose.h"
#include "core/error.h"
#include "solve/recovery.h"

namespace a3d::pipeline {

asset::Pose clip_pose(const asset::Asset& asset, const std::string& clip_name, float time) {
  const asset::AnimationClip* clip = asset::find_clip(asset, clip_name);
  if (!clip) {
    std::string names;
    for (const auto& c : asset.clips) names += (names.empty() ? "" : ", ") + c.name;
    invalid_argument("asset '{}' has no clip '{}' (clips: {})", asset.name, clip_name,
                     names.empty() ? "none" : names);
  }
  if (!std::isfinite(time)) invalid_argument("clip time must be finite");
  return asset::sample_clip(asset, *clip, time);
}

PoseError pose_error(const asset::Asset& asset, const asset::Pose& solved, const asset::Pose& truth) {
  const float diagonal = asset::bounds(asset::posed_vertices(asset, asset::rest_pose(asset.tree))).diagonal();
  auto mean_distance = [](const std::vector<Eigen::Vector3f>& a, const std::vector<Eigen::Vector3f>& b) {
    double sum = 0;
    for (size_t i = 0; i < a.size(); ++i) sum += (a[i] - b[i]).norm();
    return a.empty() ? 0.0 : sum / static_cast<double>(a.size());
  };
  PoseError e;
  e.mpjpe_percent = 100.0 * mean_distance(asset::joint_positions(asset, solved),
                                          asset::joint_positions(asset, truth)) / diagonal;
  e.vertex_percent = 100.0 * mean_distance(asset::posed_vertices(asset, solved),
                                           asset::posed_vertices(asset, truth)) / diagonal;
  return e;
}

double max_edge_stretch_percent(const asset::Asset& asset, const asset::Pose& pose) {
  const auto rest = asset::posed_vertices(asset, asset::rest_pose(asset.tree));
  const auto posed = asset::posed_vertices(asset, pose);
  const float diagonal = asset::bounds(rest).diagonal();
  const auto& indices = asset.mesh.indices;
  double worst = 0;
  for (size_t t = 0; t + 2 < indices.size(); t += 3)
    for (int e = 0; e < 3; ++e) {
      const uint32_t a = indices[t + e], b = indices[t + (e + 1) % 3];
      worst = std::max(worst, double((posed[a] - posed[b]).norm() - (rest[a] - rest[b]).norm()));
    }
  return diagonal > 0 ? 100.0 * worst / diagonal : 0.0;
}

ClipReferences clip_references(const asset::Asset& asset, const asset::Pose& frame) {
  ClipReferences r{frame, solve::representable_pose(asset, frame), solve::nearest_representable_pose(asset, frame)};
  const asset::Pose rest = asset::rest_pose(asset.tree);
  r.rest_raw = pose_error(asset, rest, r.raw);
  r.rest_representable = pose_error(asset, rest, r.representable);
  r.rest_nearest = pose_error(asset, rest, r.nearest);
  r.floor = pose_error(asset, r.nearest, r.raw);
  return r;
}

ClipErrors clip_errors(const asset::Asset& asset, const asset::Pose& pose, const ClipReferences& references) {
  ClipErrors e;
  e.raw = pose_error(asset, pose, references.raw);
  e.representable = pose_error(asset, pose, references.representable);
  e.nearest = pose_error(asset, pose, references.nearest);
  e.rest_raw = references.rest_raw;
  e.rest_representable = references.rest_representable;
  e.rest_nearest = references.rest_nearest;
  e.floor = references.floor;
  return e;
}

}  // namespace a3d::pipeline
