#include "pipeline/tail.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>

#include <spdlog/spdlog.h>

#include "asset/animation.h"
#include "asset/pose.h"
#include "keypoints/lifting.h"
#include "keypoints/guided_matching.h"
#include "keypoints/masks.h"
#include "core/error.h"
#include "pipeline/contact_sheet.h"
#include "pipeline/job.h"

namespace a3d::pipeline {
namespace detail {

// Matched correspondences start far from their targets (the rest pose is far from the target
// pose) and include wrong matches. One solve with a tight robust scale would treat every right
// match as an outlier at the start, so the scale is annealed: each round starts from the previous
// pose with a smaller scale and drops the pairs that are still far off (more than three scales).
//
// A round whose threshold would leave too few pairs to hold the pose (fewer than
// kMinAnnealedPairs) is not run: the previous round's pose stands and the result says why in
// `annealing_note` — dropping every pair is a sign that the pose is far off, not a reason to fail.
solve::SolveResult solve_annealed(solve::SolveInput input, const std::vector<double>& scales,
                                  const solve::SolveOptions& options, const CancellationToken& cancel,
                                  const std::function<void(double, const ProgressEvent&)>& progress,
                                  std::string* annealing_note) {
  if (scales.empty()) invalid_argument("at least one robust loss scale is needed");
  if (annealing_note) annealing_note->clear();
  solve::SolveResult result;
  asset::Pose start;
  const int max_iterations = std::max(1, options.max_iterations);
  for (size_t round = 0; round < scales.size(); ++round) {
    solve::SolveOptions o = options;
    o.loss_scale_px = scales[round];
    if (round > 0) {
      solve::SolveInput next = input;
      size_t kept_pairs = 0;
      for (size_t v = 0; v < next.views.size(); ++v) {
        auto& pairs = next.views[v].correspondences;
        std::vector<solve::Correspondence> kept;
        for (size_t i = 0; i < pairs.size(); ++i)
          if (result.final_errors_px[v][i] <= 3.0 * scales[round]) kept.push_back(pairs[i]);
        for (const auto& c : kept) kept_pairs += c.confidence > 0 ? 1 : 0;
        pairs = std::move(kept);
      }
      if (kept_pairs < kMinAnnealedPairs) {
        const std::string note =
            fmt::format("annealing stopped before the {:.3g} px round: only {} correspondences within {:.3g} px; "
                        "kept the {:.3g} px round's pose",
                        scales[round], kept_pairs, 3.0 * scales[round], scales[round - 1]);
        spdlog::warn("articulate: {}", note);
        if (annealing_note) *annealing_note = note;
        break;
      }
      input = std::move(next);
      start = result.pose;
      input.initial = &start;
    }
    const solve::ResidualStats first_before = result.before;
    const ProgressFn round_progress = [&](const ProgressEvent& e) {
      progress((round + std::min(1.0, static_cast<double>(e.step) / max_iterations)) / scales.size(), e);
    };
    result = solve::solve_pose(input, o, cancel, round_progress);
    if (round > 0) result.before = first_before;  // report against the rest pose, not the round's start
  }
  return result;
}

solve::SolveInput solve_input(const asset::Asset& asset, const render::Framing& framing,
                              const std::vector<render::Camera>& cameras,
                              const std::vector<keypoints::ViewCorrespondences>& views) {
  solve::SolveInput input;
  input.asset = &asset;
  input.framing = framing;
  for (const auto& view : views) {
    solve::ViewObservations obs;
    obs.camera = cameras.at(view.view);
    for (const auto& pair : view.pairs) obs.correspondences.push_back({pair.surface, pair.target_px, pair.confidence});
    input.views.push_back(std::move(obs));
  }
  return input;
}

namespace {

// The camera that sees the framed scene rotated by the view's root rotation about the framed
// origin (the solve's model, solve/reprojection_cost.h): world_to_camera · R.
render::Camera rotated_camera(render::Camera camera, const Eigen::Quaternionf& rotation) {
  Eigen::Matrix4f r = Eigen::Matrix4f::Identity();
  r.topLeftCorner<3, 3>() = rotation.normalized().toRotationMatrix();
  camera.world_to_camera = camera.world_to_camera * r;
  return camera;
}

}  // namespace

TailStages add_tail(JobPlan& plan, double weight) {
  // Rough shares, not fitted: the refinement rounds dominate, then the first matching (the demo's
  // sit frame, target-image mode: keypoints 1.3 s, solve 0.2 s, refine 4.1 s, save 0.06 s).
  TailStages t;
  t.keypoints = plan.add("keypoints", 0.15 * weight);
  t.solve = plan.add("solve", 0.30 * weight);
  t.refine = plan.add("refine", 0.50 * weight);
  t.save = plan.add("save", 0.05 * weight);
  return t;
}

void validate_job(const asset::Asset& asset, const ArticulateOptions& o) {
  if (o.views < 1 || o.views > o.max_views)
    invalid_argument("views {} outside 1..{}", o.views, o.max_views);
  if (o.image_size < 64 || o.image_size > 1024)
    invalid_argument("image size {} outside 64..1024", o.image_size);
  if (asset.mesh.triangle_count() == 0) invalid_argument("asset '{}' has no triangles", asset.name);
}

void pose_to_targets(render::Renderer& renderer, const asset::Asset& asset,
                     const std::vector<keypoints::SourceView>& sources,
                     const keypoints::SourceGeometry& geometry,
                     const std::vector<keypoints::TargetView>& targets,
                     const ArticulateOptions& options, const keypoints::KeypointModels& models,
                     const CancellationToken& cancel, const JobPlan& plan, const TailStages& stages,
                     ArticulateResult& result) {
  const asset::Pose rest = asset::rest_pose(asset.tree);
  plan.report(stages.keypoints, 0, "finding correspondences");
  result.targets.clear();
  for (const auto& t : targets) result.targets.push_back(t.image);
  result.correspondences = run_stage("keypoints", result.timings, [&] {
    auto found = keypoints::find_correspondences(sources, targets, geometry, options.keypoints, models);
    // Without one pair the solve has nothing to fit; say why here rather than let it fail vaguely.
    if (found.total_pairs() == 0)
      fail(ErrorCode::kFailedPrecondition, "no correspondences between the source renders and the targets ({}: {})",
           keypoints::to_string(found.method), found.reason);
    return found;
  });
  cancel.throw_if_cancelled("articulate");

  plan.report(stages.solve, 0, "solving the pose");
  const bool rematch = options.rematch.enabled && result.correspondences.method == keypoints::Method::kClassical;
  const bool resolve = rematch && !options.rematch.resolve_loss_scales_px.empty();
  // With a second solve the first takes the first half of the solve stage's progress.
  const double first_share = resolve ? 0.5 : 1.0;
  solve::SolveInput input = solve_input(asset, result.framing, result.cameras, result.correspondences.views);
  std::string first_note;  // set when the first solve's annealing had to stop early
  result.solve = run_stage("solve", result.timings, [&] {
    return solve_annealed(input, options.loss_scales_px, options.solve, cancel,
                          [&](double fraction, const ProgressEvent& e) {
                            plan.report(stages.solve, first_share * fraction, e.message, e);
                          },
                          &first_note);
  });
  if (rematch) {
    cancel.throw_if_cancelled("articulate");
    plan.report(stages.solve, first_share, "re-matching against the solved pose");
    result.correspondences.views = run_stage("rematch", result.timings, [&] {
      const double radius = rematch_radius_px(result.solve, options.rematch);
      const auto predictions = predict_source_pixels(renderer, asset, result.framing, result.cameras, sources,
                                                     result.solve, options.render,
                                                     options.rematch.visibility_tolerance_px);
      auto views = rematch_views(sources, targets, geometry, result.correspondences.views, predictions, radius,
                                 options.rematch, options.keypoints.classical);
      size_t before = result.correspondences.total_pairs(), after = 0;
      for (const auto& v : views) after += v.pairs.size();
      spdlog::info("articulate: pose-guided re-matching within {:.2f} px: {} → {} correspondences", radius, before,
                   after);
      if (after == 0) fail(ErrorCode::kFailedPrecondition, "no correspondence agrees with the solved pose");
      return views;
    });
    input = solve_input(asset, result.framing, result.cameras, result.correspondences.views);
  }
  if (resolve) {
    const asset::Pose first_pose = result.solve.pose;
    input.initial = &first_pose;
    result.solve = run_stage("resolve", result.timings, [&] {
      return solve_annealed(input, options.rematch.resolve_loss_scales_px, options.solve, cancel,
                            [&](double fraction, const ProgressEvent& e) {
                              plan.report(stages.solve, first_share + (1.0 - first_share) * fraction, e.message, e);
                            });
    });
    input.initial = nullptr;
  }
  result.solve.after = solve::reprojection_stats(asset, result.framing, input.views, result.solve.pose);
  plan.report(stages.refine, 0, "refining: matching renders of the solved pose");
  run_stage("refine", result.timings, [&] {
    refine_by_synthesis(renderer, asset, targets, options, models, cancel,
                        [&](double fraction, const std::string& message) {
                          plan.report(stages.refine, fraction, message);
                        },
                        result);
  });
  if (!first_note.empty() && !result.rounds.empty()) result.rounds.front().note = first_note;
  // Errors are reported over the set the pose was last judged by (the chosen round's), from the
  // rest pose; the annealed rounds drop pairs, so the final error is over every one of them.
  input = solve_input(asset, result.framing, result.cameras, result.correspondences.views);
  result.solve.before = solve::reprojection_stats(asset, result.framing, input.views, rest);
  result.solve.after = solve::reprojection_stats(asset, result.framing, input.views, result.solve.pose);
  result.pose = result.solve.pose;
  result.joint_rotations.clear();
  for (size_t j = 0; j < asset.skeleton.joints.size() && j < result.solve.joint_rotations.size(); ++j)
    result.joint_rotations[asset.skeleton.joints[j].name] = result.solve.joint_rotations[j];
  cancel.throw_if_cancelled("articulate");

  plan.report(stages.save, 0, "saving the posed asset");
  run_stage("save", result.timings, [&] {
    result.glb = asset::save_posed_glb(asset, result.pose, options.save);
    result.posed_renders = renderer.render(asset, result.pose, result.framing, result.cameras, options.render);
    const keypoints::SourceGeometry posed = keypoints::source_geometry(asset, result.pose, result.framing);
    // Refinement rounds found matches on renders of intermediate poses; the sheet's source column
    // is the rest pose, so every match is drawn where its surface point shows at rest.
    const keypoints::SourceGeometry at_rest = keypoints::source_geometry(asset, rest, result.framing);
    std::vector<keypoints::ViewCorrespondences> drawn = result.correspondences.views;
    std::vector<std::vector<Eigen::Vector2f>> reprojected;
    for (auto& view : drawn) {
      auto& row = reprojected.emplace_back();
      const render::Camera& camera = result.cameras[view.view];
      for (auto& pair : view.pairs) {
        row.push_back(camera.project(keypoints::surface_position(posed, pair.surface)));
        pair.source_px = camera.project(keypoints::surface_position(at_rest, pair.surface));
      }
    }
    result.contact_sheet =
        make_contact_sheet(result.source_renders, result.targets, result.posed_renders, drawn, reprojected);
  });
  plan.report(stages.save, 1, fmt::format("done in {:.2f} s: reprojection error {:.2f} px → {:.2f} px",
                                          result.total_seconds(), result.solve.before.mean_px,
                                          result.solve.after.mean_px));
}

}  // namespace detail

using namespace detail;

double ArticulateResult::total_seconds() const {
  double s = 0;
  for (const auto& t : timings) s += t.seconds;
  return s;
}

std::vector<render::Camera> job_cameras(const ArticulateOptions& options) {
  return render::reference_views(options.views, options.image_size);
}

render::Framing job_framing(const asset::Asset& asset) {
  return render::rest_framing(asset);
}

solve::SolveResult solve_correspondences(const asset::Asset& asset, const render::Framing& framing,
                                         const std::vector<render::Camera>& cameras,
                                         const std::vector<keypoints::ViewCorrespondences>& views,
                                         const std::vector<double>& loss_scales_px,
                                         const solve::SolveOptions& options, const asset::Pose* initial,
                                         const CancellationToken& cancel, const ProgressFn& progress) {
  solve::SolveInput input = solve_input(asset, framing, cameras, views);
  input.initial = initial;
  return solve_annealed(std::move(input), loss_scales_px, options, cancel,
                        [&](double, const ProgressEvent& e) {
                          if (progress) progress(e);
                        });
}

double rematch_radius_px(const solve::SolveResult& solved, const RematchOptions& options) {
  if (!(options.radius_noise_scales > 0) || !(options.min_radius_px > 0))
    invalid_argument("re-matching radius: noise scales {} and minimum {} px must be positive",
                     options.radius_noise_scales, options.min_radius_px);
  std::vector<double> errors;
  for (const auto& view : solved.final_errors_px) errors.insert(errors.end(), view.begin(), view.end());
  if (errors.empty()) return options.min_radius_px;
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  // The distance of a 2D error with σ per coordinate has median σ·√(2 ln 2) (Rayleigh).
  const double sigma = errors[errors.size() / 2] / std::sqrt(2.0 * std::log(2.0));
  return std::max(options.min_radius_px, options.radius_noise_scales * sigma);
}

std::vector<keypoints::DensePrediction> predict_source_pixels(render::Renderer& renderer, const asset::Asset& asset,
                                                              const render::Framing& framing,
                                                              const std::vector<render::Camera>& cameras,
                                                              const std::vector<keypoints::SourceView>& sources,
                                                              const solve::SolveResult& solved,
                                                              const render::RenderOptions& render_options,
                                                              double visibility_tolerance_px) {
  if (sources.size() != cameras.size())
    invalid_argument("prediction: {} source views for {} cameras", sources.size(), cameras.size());
  std::vector<render::Camera> seen_from;
  for (size_t v = 0; v < cameras.size(); ++v)
    seen_from.push_back(v < solved.view_root_rotations.size() ? rotated_camera(cameras[v], solved.view_root_rotations[v])
                                                               : cameras[v]);
  const auto posed_renders = renderer.render(asset, solved.pose, framing, seen_from, render_options);
  const keypoints::SourceGeometry posed = keypoints::source_geometry(asset, solved.pose, framing);
  std::vector<keypoints::DensePrediction> out;
  for (size_t v = 0; v < sources.size(); ++v) {
    const keypoints::SourceView& source = sources[v];
    const render::Camera& camera = seen_from[v];
    const render::ViewImages& posed_view = posed_renders[v];
    keypoints::DensePrediction p;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    p.target_px = cv::Mat(source.triangle_ids.size(), CV_32FC2, cv::Scalar(nan, nan));
    p.visible = cv::Mat(source.triangle_ids.size(), CV_8UC1, cv::Scalar(0));
    const float tolerance = static_cast<float>(visibility_tolerance_px) / camera.focal_px();
    for (int y = 0; y < source.triangle_ids.rows; ++y) {
      for (int x = 0; x < source.triangle_ids.cols; ++x) {
        const int triangle = source.triangle_ids.at<int32_t>(y, x);
        if (triangle < 0) continue;
        const cv::Vec2f b = source.barycentrics.at<cv::Vec2f>(y, x);
        const Eigen::Vector3f point =
            keypoints::surface_position(posed, {static_cast<uint32_t>(triangle), b[0], b[1]});
        const Eigen::Vector2f px = camera.project(point);
        p.target_px.at<cv::Vec2f>(y, x) = cv::Vec2f(px.x(), px.y());
        asset::SurfacePoint there;
        if (!posed_view.surface_point(static_cast<int>(std::floor(px.x())), static_cast<int>(std::floor(px.y())),
                                      &there))
          continue;
        // The render shows some surface at the pixel; the point is visible if it is that surface.
        if ((keypoints::surface_position(posed, there) - point).norm() <= tolerance * camera.depth(point))
          p.visible.at<uint8_t>(y, x) = 255;
      }
    }
    out.push_back(std::move(p));
  }
  return out;
}

std::vector<keypoints::ViewCorrespondences> rematch_views(const std::vector<keypoints::SourceView>& sources,
                                                          const std::vector<keypoints::TargetView>& targets,
                                                          const keypoints::SourceGeometry& geometry,
                                                          const std::vector<keypoints::ViewCorrespondences>& views,
                                                          const std::vector<keypoints::DensePrediction>& predictions,
                                                          double radius_px, const RematchOptions& options,
                                                          const keypoints::ClassicalOptions& classical,
                                                          std::vector<keypoints::RematchCounts>* counts) {
  if (predictions.size() != sources.size() || targets.size() != sources.size())
    invalid_argument("re-matching: {} predictions and {} targets for {} source views", predictions.size(),
                     targets.size(), sources.size());
  keypoints::PoseGuidedOptions matching = options.matching;
  matching.radius_px = static_cast<float>(radius_px);
  // Every match's distance from its own prediction: the evidence the other views give.
  std::vector<std::vector<keypoints::PoseEvidence>> per_view(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    const size_t v = static_cast<size_t>(views[i].view);
    if (v >= sources.size()) invalid_argument("re-matching: view {} of {}", views[i].view, sources.size());
    for (const auto& c : views[i].pairs) {
      const int x = static_cast<int>(c.source_px.x()), y = static_cast<int>(c.source_px.y());
      if (x < 0 || y < 0 || x >= predictions[v].target_px.cols || y >= predictions[v].target_px.rows) continue;
      const cv::Vec2f p = predictions[v].target_px.at<cv::Vec2f>(y, x);
      if (!std::isfinite(p[0]) || !std::isfinite(p[1])) continue;
      per_view[i].push_back({keypoints::neighbourhood_of(c, geometry),
                             (Eigen::Vector2f(p[0], p[1]) - c.target_px).norm()});
    }
  }
  std::vector<keypoints::ViewCorrespondences> out;
  if (counts) counts->clear();
  for (size_t i = 0; i < views.size(); ++i) {
    const auto& view = views[i];
    const size_t v = static_cast<size_t>(view.view);
    std::vector<keypoints::PoseEvidence> others;
    for (size_t j = 0; j < views.size(); ++j)
      if (j != i) others.insert(others.end(), per_view[j].begin(), per_view[j].end());
    const cv::Mat mask = keypoints::dilate_mask(keypoints::target_mask(targets[v], v), classical.target_mask_dilate_px);
    keypoints::RematchCounts c;
    out.push_back({view.view, keypoints::rematch_with_prediction(sources[v], targets[v].image, mask, geometry, view.pairs,
                                                                 predictions[v], geometry.empty() ? nullptr : &others,
                                                                 matching, classical.local, classical.lift, &c)});
    if (counts) counts->push_back(c);
  }
  return out;
}

}  // namespace a3d::pipeline
