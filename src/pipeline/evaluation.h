// A solved pose against a known answer: the ground-truth checks of the target-image mode (a clip
// frame of the asset itself as the target), shared by the tool, the server and the benchmarks.
#pragma once

#include <string>

#include "asset/model.h"

namespace a3d::pipeline {

// The pose of clip `clip_name` at `time` (kInvalidArgument naming the clips present if unknown).
asset::Pose clip_pose(const asset::Asset& asset, const std::string& clip_name, float time);

// How far a solved pose is from a known one: mean joint and vertex position errors as % of the
// rest-pose bounding-box diagonal.
struct PoseError {
  double mpjpe_percent = 0;
  double vertex_percent = 0;
};
PoseError pose_error(const asset::Asset& asset, const asset::Pose& solved, const asset::Pose& truth);

// The largest growth of any triangle edge under `pose` over its rest length, in % of the rest
// bounding-box diagonal: how badly the pose tears the mesh (a hoof left on its IK controller while
// its leg moves away stretches the triangles between them across the gap).
double max_edge_stretch_percent(const asset::Asset& asset, const asset::Pose& pose);

// A pose (and the rest pose, for scale) against a clip frame three ways. The solve's model is a
// rotation per joint plus the root translations, and clips may also move bones by translation,
// which no solve of images can express:
// - raw: against the frame itself;
// - representable: against the frame with the bone translations dropped (solve::representable_pose);
//   where a clip lifts a limb by translating it, this reference keeps the limb at rest although the
//   images show it moved;
// - nearest: against the representable pose nearest the frame (solve::nearest_representable_pose),
//   the closest any solve can come; `floor` is that pose's own distance from the frame.
struct ClipErrors {
  PoseError raw, representable, nearest;
  PoseError rest_raw, rest_representable, rest_nearest;
  PoseError floor;
};

// The references of one clip frame and the rest pose's errors against them, computed once for
// any number of poses.
struct ClipReferences {
  asset::Pose raw, representable, nearest;
  PoseError rest_raw, rest_representable, rest_nearest;
  PoseError floor;  // the nearest representable pose against the raw frame
};
ClipReferences clip_references(const asset::Asset& asset, const asset::Pose& frame);
ClipErrors clip_errors(const asset::Asset& asset, const asset::Pose& pose, const ClipReferences& references);

}  // namespace a3d::pipeline
