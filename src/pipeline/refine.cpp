#include "pipeline/refine.h"

#include <algorithm>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "asset/pose.h"
#include "keypoints/lifting.h"
#include "keypoints/masks.h"
#include "pipeline/job.h"

namespace a3d::pipeline::detail {
namespace {

double max_joint_change_percent(const asset::Asset& asset, const asset::Pose& a, const asset::Pose& b,
                                float diagonal) {
  const auto pa = asset::joint_positions(asset, a), pb = asset::joint_positions(asset, b);
  double worst = 0;
  for (size_t j = 0; j < pa.size() && j < pb.size(); ++j) worst = std::max(worst, double((pa[j] - pb[j]).norm()));
  return diagonal > 0 ? 100.0 * worst / diagonal : 0.0;
}

// Per view, this round's matches followed by those of the earlier rounds.
std::vector<keypoints::ViewCorrespondences> merged(const std::vector<keypoints::ViewCorrespondences>& now,
                                                   const std::vector<keypoints::ViewCorrespondences>& before) {
  std::vector<keypoints::ViewCorrespondences> out = now;
  for (const auto& view : before) {
    auto it = std::find_if(out.begin(), out.end(), [&](const auto& v) { return v.view == view.view; });
    if (it == out.end()) out.push_back(view);
    else it->pairs.insert(it->pairs.end(), view.pairs.begin(), view.pairs.end());
  }
  return out;
}

// Σ confidence · min(e², s²) / s² over the pairs: how many matches the pose leaves unexplained,
// each counted by how far off it is up to the scale.
double evidence_cost(const asset::Asset& asset, const render::Framing& framing,
                     const std::vector<render::Camera>& cameras, const std::vector<keypoints::ViewCorrespondences>& views,
                     const asset::Pose& pose, double scale_px) {
  const keypoints::SourceGeometry posed = keypoints::source_geometry(asset, pose, framing);
  const double s2 = scale_px * scale_px;
  double cost = 0;
  for (const auto& view : views) {
    const render::Camera& camera = cameras.at(static_cast<size_t>(view.view));
    for (const auto& pair : view.pairs) {
      const Eigen::Vector2f px = camera.project(keypoints::surface_position(posed, pair.surface));
      const double e2 = px.allFinite() ? static_cast<double>((px - pair.target_px).squaredNorm()) : s2;
      cost += pair.confidence * std::min(e2, s2) / s2;
    }
  }
  return cost;
}

struct Candidate {
  solve::SolveResult solve;
  keypoints::CorrespondenceResult correspondences;
};

// The rest pose as a solve result: what the job returns when no solved pose explains the matches
// better than leaving the rig as it is.
solve::SolveResult rest_result(const asset::Asset& asset, solve::SolveResult like) {
  like.pose = asset::rest_pose(asset.tree);
  for (size_t j = 0; j < like.joint_rotations.size() && j < asset.skeleton.joints.size(); ++j)
    like.joint_rotations[j] = like.pose.local.at(static_cast<size_t>(asset.skeleton.joints[j].node)).rotation;
  for (auto& q : like.view_root_rotations) q = Eigen::Quaternionf::Identity();
  for (auto& t : like.root_translations) t = Eigen::Vector3f::Zero();
  return like;
}

}  // namespace

std::vector<cv::Mat> target_masks(const std::vector<keypoints::TargetView>& targets) {
  std::vector<cv::Mat> masks;
  for (size_t v = 0; v < targets.size(); ++v) masks.push_back(keypoints::target_mask(targets[v], v));
  return masks;
}

double silhouette_iou(const std::vector<render::ViewImages>& renders, const std::vector<cv::Mat>& masks) {
  if (renders.size() != masks.size() || renders.empty())
    invalid_argument("silhouette overlap: {} renders for {} target masks", renders.size(), masks.size());
  double sum = 0;
  for (size_t v = 0; v < renders.size(); ++v) {
    if (renders[v].mask.size() != masks[v].size())
      invalid_argument("silhouette overlap: view {} render is {}x{}, its target mask {}x{}", v, renders[v].mask.cols,
                       renders[v].mask.rows, masks[v].cols, masks[v].rows);
    const cv::Mat a = renders[v].mask != 0, b = masks[v] != 0;
    const int both = cv::countNonZero(a & b), either = cv::countNonZero(a | b);
    sum += either > 0 ? static_cast<double>(both) / either : 1.0;
  }
  return sum / static_cast<double>(renders.size());
}

double image_distance(const std::vector<render::ViewImages>& renders, const std::vector<keypoints::TargetView>& targets,
                      const std::vector<cv::Mat>& masks) {
  if (renders.size() != targets.size() || renders.size() != masks.size() || renders.empty())
    invalid_argument("image distance: {} renders for {} targets and {} masks", renders.size(), targets.size(),
                     masks.size());
  double sum = 0;
  for (size_t v = 0; v < renders.size(); ++v) {
    cv::Mat a, b;
    cv::GaussianBlur(keypoints::to_gray(renders[v].color), a, cv::Size(0, 0), 1.5);
    cv::GaussianBlur(keypoints::to_gray(targets[v].image), b, cv::Size(0, 0), 1.5);
    if (a.size() != b.size() || a.size() != masks[v].size())
      invalid_argument("image distance: view {} render is {}x{}, its target {}x{}", v, a.cols, a.rows, b.cols, b.rows);
    cv::Mat diff;
    cv::absdiff(a, b, diff);
    const cv::Mat region = (renders[v].mask != 0) | (masks[v] != 0);
    const int n = cv::countNonZero(region);
    sum += n > 0 ? cv::mean(diff, region)[0] / 255.0 : 0.0;
  }
  return sum / static_cast<double>(renders.size());
}

void refine_by_synthesis(render::Renderer& renderer, const asset::Asset& asset,
                         const std::vector<keypoints::TargetView>& targets, const ArticulateOptions& options,
                         const keypoints::KeypointModels& models, const CancellationToken& cancel,
                         const std::function<void(double, const std::string&)>& progress,
                         ArticulateResult& result) {
  const RefineOptions& o = options.refine;
  if (o.max_rounds < 0 || o.max_rounds > 20) invalid_argument("refinement rounds {} outside 0..20", o.max_rounds);
  if (o.max_rounds > 0 && o.loss_scales_px.empty()) invalid_argument("refinement needs at least one robust loss scale");
  if (!(o.min_joint_change_percent >= 0)) invalid_argument("refinement: minimum joint change must be ≥ 0");
  if (!(o.evidence_scale_px > 0)) invalid_argument("refinement: evidence scale must be positive");
  const float diagonal = asset::bounds(asset::posed_vertices(asset, asset::rest_pose(asset.tree))).diagonal();
  const std::vector<cv::Mat> masks = target_masks(targets);

  // The round being judged: its pose's render is both its silhouette score and the next round's source.
  std::vector<render::ViewImages> renders =
      renderer.render(asset, result.solve.pose, result.framing, result.cameras, options.render);
  RefineRound first;
  first.correspondences = result.correspondences.total_pairs();
  first.silhouette_iou = silhouette_iou(renders, masks);
  first.image_distance = image_distance(renders, targets, masks);
  first.max_joint_change_percent =
      max_joint_change_percent(asset, asset::rest_pose(asset.tree), result.solve.pose, diagonal);
  first.reprojection_px = result.solve.after.mean_px;
  result.rounds = {first};

  // Every match found so far, over all rounds (the first solve's included).
  std::vector<keypoints::ViewCorrespondences> evidence = result.correspondences.views;

  std::vector<Candidate> candidates{{result.solve, result.correspondences}};
  const solve::SolveResult* current = &candidates.back().solve;

  for (int round = 1; round <= o.max_rounds; ++round) {
    cancel.throw_if_cancelled("articulate");
    progress(static_cast<double>(round - 1) / o.max_rounds,
             fmt::format("refinement round {} of {}: matching the current pose's renders", round, o.max_rounds));
    Timer timer;
    RefineRound r;
    r.round = round;
    const auto sources = keypoints::source_views(renders, result.cameras);
    const keypoints::SourceGeometry geometry = keypoints::source_geometry(asset, current->pose, result.framing);
    // A round that cannot match or solve ends the refinement; the rounds before it stand.
    const auto end_refinement = [&](std::string why) {
      r.note = std::move(why);
      r.seconds = timer.seconds();
      spdlog::warn("articulate: refinement round {}: {}", round, r.note);
      result.rounds.push_back(std::move(r));
    };
    const auto ends_the_job = [](const Error& e) {
      return e.code() == ErrorCode::kCancelled || e.code() == ErrorCode::kDeadlineExceeded;
    };
    keypoints::CorrespondenceResult found;
    try {
      found = keypoints::find_correspondences(sources, targets, geometry, options.keypoints, models);
    } catch (const Error& e) {
      if (ends_the_job(e)) throw;
      end_refinement(fmt::format("matching failed ({}); refinement ended", e.what()));
      break;
    }
    r.correspondences = found.total_pairs();
    if (r.correspondences < kMinAnnealedPairs) {
      end_refinement(fmt::format("found only {} correspondences against the current pose; refinement ended",
                                 r.correspondences));
      break;
    }
    cancel.throw_if_cancelled("articulate");
    const asset::Pose start = current->pose;
    evidence = merged(found.views, evidence);
    const std::vector<keypoints::ViewCorrespondences> solved_over = o.accumulate ? evidence : found.views;
    solve::SolveInput input = solve_input(
        asset, result.framing, result.cameras,
        o.silhouette ? merged(solved_over, keypoints::silhouette_correspondences(sources, masks, o.silhouette_pairs))
                     : solved_over);
    input.initial = &start;
    solve::SolveResult solved;
    try {
      solved = solve_annealed(input, o.loss_scales_px, options.solve, cancel, [](double, const ProgressEvent&) {},
                              &r.note);
    } catch (const Error& e) {
      if (ends_the_job(e)) throw;
      end_refinement(fmt::format("solve failed ({}); refinement ended", e.what()));
      break;
    }
    solved.after = solve::reprojection_stats(asset, result.framing, input.views, solved.pose);
    renders = renderer.render(asset, solved.pose, result.framing, result.cameras, options.render);
    r.silhouette_iou = silhouette_iou(renders, masks);
    r.image_distance = image_distance(renders, targets, masks);
    r.max_joint_change_percent = max_joint_change_percent(asset, start, solved.pose, diagonal);
    r.reprojection_px = solved.after.mean_px;
    r.seconds = timer.seconds();
    spdlog::info("articulate: refinement round {}: {} correspondences ({} solved over), silhouette overlap {:.4f}, "
                 "largest joint move {:.2f} %, reprojection {:.2f} px",
                 round, r.correspondences, input.views.empty() ? 0 : solved.after.count, r.silhouette_iou,
                 r.max_joint_change_percent, r.reprojection_px);
    found.views = solved_over;
    candidates.push_back({std::move(solved), std::move(found)});
    current = &candidates.back().solve;
    const bool converged = r.max_joint_change_percent < o.min_joint_change_percent;
    if (converged && r.note.empty())
      r.note = fmt::format("converged: no joint moved more than {:.3g} % of the diagonal", o.min_joint_change_percent);
    result.rounds.push_back(std::move(r));
    if (converged) break;
  }

  // The choice. Matches can be fitted by a wrong pose (a limb on the wrong side, a root slid along
  // the viewing rays) but the silhouette cannot, so only the poses whose render overlaps the
  // targets within `silhouette_margin` of the best overlap compete, and of those the one that
  // explains every round's matches best is kept. The rest pose competes too (its render is the
  // job's source render): a target at or near rest is not worth a pose fitted to wrong matches.
  // candidates[c] is round c: a round that found too few matches ends the loop without one.
  for (size_t c = 0; c < candidates.size(); ++c)
    result.rounds[c].evidence_cost = evidence_cost(asset, result.framing, result.cameras, evidence,
                                                   candidates[c].solve.pose, o.evidence_scale_px);
  const double rest_iou = silhouette_iou(result.source_renders, masks);
  const double rest_image = image_distance(result.source_renders, targets, masks);
  const double rest_cost = evidence_cost(asset, result.framing, result.cameras, evidence,
                                         asset::rest_pose(asset.tree), o.evidence_scale_px);
  double best_iou = o.rest_candidate ? rest_iou : 0.0;
  for (size_t c = 0; c < candidates.size(); ++c) best_iou = std::max(best_iou, result.rounds[c].silhouette_iou);
  int chosen = -2;  // −1 = rest
  double chosen_score = 0;
  const auto consider = [&](int which, double iou, double cost, double image) {
    const bool eligible = o.choice == RefineOptions::Choice::kSilhouette || iou >= best_iou - o.silhouette_margin;
    const double score = o.choice == RefineOptions::Choice::kSilhouette ? -iou
                         : o.choice == RefineOptions::Choice::kImage    ? image
                                                                        : cost;
    if (eligible && (chosen == -2 || score < chosen_score)) chosen = which, chosen_score = score;
  };
  for (size_t c = 0; c < candidates.size(); ++c)
    consider(static_cast<int>(c), result.rounds[c].silhouette_iou, result.rounds[c].evidence_cost,
             result.rounds[c].image_distance);
  if (o.rest_candidate) consider(-1, rest_iou, rest_cost, rest_image);
  result.chosen_round = chosen;
  if (chosen == -1) {
    // The correspondences reported are the last round's, over which the rest pose was judged.
    spdlog::info("articulate: kept the rest pose (silhouette overlap {:.4f}, evidence {:.1f}): no solved round "
                 "explains the targets better",
                 rest_iou, rest_cost);
    progress(1.0, "refinement kept the rest pose: no solved round explains the targets better");
    result.solve = rest_result(asset, std::move(candidates.back().solve));
    result.correspondences = std::move(candidates.back().correspondences);
    return;
  }
  progress(1.0, fmt::format("refinement kept round {} of {}", chosen, candidates.size() - 1));
  result.solve = std::move(candidates[static_cast<size_t>(chosen)].solve);
  result.correspondences = std::move(candidates[static_cast<size_t>(chosen)].correspondences);
}

}  // namespace a3d::pipeline::detail
