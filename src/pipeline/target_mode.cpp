#include "pipeline/target_mode.h"

#include <memory>

#include <spdlog/spdlog.h>

#include "asset/pose.h"
#include "core/error.h"
#include "pipeline/evaluation.h"
#include "pipeline/job.h"

namespace a3d::pipeline {

using namespace detail;

std::vector<keypoints::TargetView> render_clip_targets(render::Renderer& renderer,
                                                       const asset::Asset& asset,
                                                       const std::string& clip_name, float time,
                                                       const ArticulateOptions& options) {
  return render_pose_targets(renderer, asset, clip_pose(asset, clip_name, time), options);
}

std::vector<keypoints::TargetView> render_pose_targets(render::Renderer& renderer, const asset::Asset& asset,
                                                       const asset::Pose& pose, const ArticulateOptions& options) {
  const auto renders = renderer.render(asset, pose, job_framing(asset), job_cameras(options), options.render);
  std::vector<keypoints::TargetView> targets;
  for (const auto& r : renders) targets.push_back({r.color, r.mask});
  return targets;
}

ArticulateResult articulate_to_targets(render::Renderer& renderer, const asset::Asset& asset,
                                       const std::vector<keypoints::TargetView>& targets,
                                       const ArticulateOptions& options,
                                       const keypoints::KeypointModels& models,
                                       const CancellationToken& cancel, const ProgressFn& progress) {
  validate_job(asset, options);
  if (targets.size() != static_cast<size_t>(options.views))
    invalid_argument("{} target images given for {} views", targets.size(), options.views);
  // Shares of the target-image job, measured on the sample (render is cheap, the solve dominates).
  JobPlan plan(progress);
  const size_t render_stage = plan.add("render", 0.05);
  const TailStages tail = add_tail(plan, 0.95);
  ArticulateResult result;
  result.cameras = job_cameras(options);
  result.framing = job_framing(asset);
  const asset::Pose rest = asset::rest_pose(asset.tree);

  try {
    plan.report(render_stage, 0, fmt::format("rendering {} views of '{}'", options.views, asset.name));
    result.source_renders = run_stage("render", result.timings, [&] {
      return renderer.render(asset, rest, result.framing, result.cameras, options.render);
    });
    cancel.throw_if_cancelled("articulate");
    const auto sources = keypoints::source_views(result.source_renders, result.cameras);
    pose_to_targets(renderer, asset, sources, keypoints::source_geometry(asset, rest, result.framing), targets, options,
                    models, cancel, plan, tail, result);
  } catch (const Error& e) {
    spdlog::warn("articulate: job failed: {}", e.what());
    throw JobFailure(e, std::make_shared<ArticulateResult>(std::move(result)));
  }
  return result;
}

}  // namespace a3d::pipeline
