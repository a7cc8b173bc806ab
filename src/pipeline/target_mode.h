// The target-image mode of the Articulate job: the caller supplies one target image per view
// (photos, renders of another pose, or the asset's own animation frame for a ground-truth check,
// evaluation.h), and the shared tail (tail.h) poses the asset to them.
#pragma once

#include <string>
#include <vector>

#include "pipeline/tail.h"

namespace a3d::pipeline {

// Poses `asset` so that its renders match `targets` (one per view of job_cameras(options)).
// Throws a3d::Error naming the stage that failed ("keypoints: ...", "solve: ..."); a JobFailure
// (an Error) once the stages have started, carrying the partial result.
ArticulateResult articulate_to_targets(render::Renderer& renderer, const asset::Asset& asset,
                                       const std::vector<keypoints::TargetView>& targets,
                                       const ArticulateOptions& options,
                                       const keypoints::KeypointModels& models = {},
                                       const CancellationToken& cancel = {},
                                       const ProgressFn& progress = {});

// Ground-truth targets: the asset itself in `pose`, rendered through the job's cameras (the
// target-image mode then has a known answer).
std::vector<keypoints::TargetView> render_pose_targets(render::Renderer& renderer, const asset::Asset& asset,
                                                       const asset::Pose& pose, const ArticulateOptions& options);

// render_pose_targets of the frame at `time` of clip `clip_name`.
std::vector<keypoints::TargetView> render_clip_targets(render::Renderer& renderer,
                                                       const asset::Asset& asset,
                                                       const std::string& clip_name, float time,
                                                       const ArticulateOptions& options);

}  // namespace a3d::pipeline
