#include "pipeline/refine.h"

#include <algorithm>
#include <cmath>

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

std::vector<cv::Mat> blurred_luminance(const std::vector<keypoints::TargetView>& targets) {
  std::vector<cv::Mat> out;
  for (const auto& t : targets) {
    cv::Mat gray;
    cv::GaussianBlur(keypoints::to_gray(t.image), gray, cv::Size(0, 0), 1.5);
    out.push_back(std::move(gray));
  }
  return out;
}

double image_distance(const std::vector<render::ViewImages>& renders, const std::vector<cv::Mat>& blurred_targets,
                      const std::vector<cv::Mat>& masks) {
  if (renders.size() != blurred_targets.size() || renders.size() != masks.size() || renders.empty())
    invalid_argument("image distance: {} renders for {} targets and {} masks", renders.size(), blurred_targets.size(),
                     masks.size());
  double sum = 0;
  for (size_t v = 0; v < renders.size(); ++v) {
    cv::Mat a;
    cv::GaussianBlur(keypoints::to_gray(renders[v].color), a, cv::Size(0, 0), 1.5);
    const cv::Mat& b = blurred_targets[v];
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

namespace {

// The refinement's state: every candidate pose (a solved round of some chain), its round's record
// in result.rounds, and every match found so far by any round of any chain.
class Refinement {
 public:
  Refinement(render::Renderer& renderer, const asset::Asset& asset, const std::vector<keypoints::TargetView>& targets,
             const ArticulateOptions& options, const keypoints::KeypointModels& models,
             const CancellationToken& cancel, ArticulateResult& result)
      : renderer_(renderer), asset_(asset), targets_(targets), options_(options), models_(models), cancel_(cancel),
        result_(result), masks_(target_masks(targets)), blurred_targets_(blurred_luminance(targets)),
        diagonal_(asset::bounds(asset::posed_vertices(asset, asset::rest_pose(asset.tree))).diagonal()) {}

  const std::vector<cv::Mat>& masks() const { return masks_; }

  // The first solve, round 0 of the main chain; returns its pose's render.
  std::vector<render::ViewImages> add_first() {
    std::vector<render::ViewImages> renders =
        renderer_.render(asset_, result_.solve.pose, result_.framing, result_.cameras, options_.render);
    RefineRound first;
    first.correspondences = result_.correspondences.total_pairs();
    first.silhouette_iou = silhouette_iou(renders, masks_);
    first.image_distance = image_distance(renders, blurred_targets_, masks_);
    first.max_joint_change_percent =
        max_joint_change_percent(asset_, asset::rest_pose(asset_.tree), result_.solve.pose, diagonal_);
    first.reprojection_px = result_.solve.after.mean_px;
    result_.rounds = {first};
    evidence_ = result_.correspondences.views;
    candidates_.push_back({result_.solve, result_.correspondences, 0});
    return renders;
  }

  double best_iou() const {
    double best = 0;
    for (const Candidate& c : candidates_) best = std::max(best, result_.rounds[c.round].silhouette_iou);
    return best;
  }

  // A chain of rounds: where it stands, and the matches its own rounds found.
  struct Chain {
    std::string name;                                       // "" = the main chain, from the first solve
    asset::Pose pose;                                       // its latest pose
    std::vector<render::ViewImages> renders;                // that pose's render
    std::vector<keypoints::ViewCorrespondences> evidence;   // its rounds' matches
    int rounds = 0;                                         // rounds run so far
    size_t last_correspondences = 0;                        // found by its latest round
    bool ended = false;                                     // converged, or a round could not match or solve
  };

  // Rounds of render → match → solve of `chain` until it has run `until` rounds, its pose stops
  // changing or a round cannot match or solve. `first_scales` anneal the chain's first solve (a
  // chain from an alternative start needs the first pass's wide scales).
  void run_rounds(Chain& chain, int until, const std::vector<double>& first_scales,
                  const std::function<void(int, const std::string&)>& progress) {
    const RefineOptions& o = options_.refine;
    const std::string from = chain.name.empty() ? "" : " from " + chain.name;
    while (!chain.ended && chain.rounds < until) {
      const int round = ++chain.rounds;
      cancel_.throw_if_cancelled("articulate");
      progress(round, fmt::format("refinement round {} of {}{}: matching the current pose's renders", round,
                                  o.max_rounds, from));
      Timer timer;
      RefineRound r;
      r.round = round;
      r.start = chain.name;
      const auto sources = keypoints::source_views(chain.renders, result_.cameras);
      const keypoints::SourceGeometry geometry = keypoints::source_geometry(asset_, chain.pose, result_.framing);
      // A round that cannot match or solve ends its chain; the rounds before it stand.
      const auto end_chain = [&](std::string why) {
        r.note = std::move(why);
        r.seconds = timer.seconds();
        spdlog::warn("articulate: refinement round {}{}: {}", round, from, r.note);
        result_.rounds.push_back(std::move(r));
        chain.ended = true;
        chain.last_correspondences = 0;
      };
      const auto ends_the_job = [](const Error& e) {
        return e.code() == ErrorCode::kCancelled || e.code() == ErrorCode::kDeadlineExceeded;
      };
      keypoints::CorrespondenceResult found;
      try {
        found = keypoints::find_correspondences(sources, targets_, geometry, options_.keypoints, models_);
      } catch (const Error& e) {
        if (ends_the_job(e)) throw;
        end_chain(fmt::format("matching failed ({}); refinement ended", e.what()));
        return;
      }
      r.correspondences = found.total_pairs();
      if (r.correspondences < kMinAnnealedPairs) {
        end_chain(fmt::format("found only {} correspondences against the current pose; refinement ended",
                              r.correspondences));
        return;
      }
      cancel_.throw_if_cancelled("articulate");
      evidence_ = merged(found.views, evidence_);
      // A chain from an alternative start solves over its own matches only: the other chains'
      // were found on renders of another body orientation, whose wrong matches would pull it back.
      chain.evidence = merged(found.views, chain.evidence);
      const std::vector<keypoints::ViewCorrespondences> solved_over =
          !o.accumulate ? found.views : chain.name.empty() ? evidence_ : chain.evidence;
      solve::SolveInput input = solve_input(
          asset_, result_.framing, result_.cameras,
          o.silhouette ? merged(solved_over, keypoints::silhouette_correspondences(sources, masks_, o.silhouette_pairs))
                       : solved_over);
      input.initial = &chain.pose;
      solve::SolveResult solved;
      try {
        solved = solve_annealed(input, round == 1 ? first_scales : o.loss_scales_px, options_.solve, cancel_,
                                [](double, const ProgressEvent&) {}, &r.note);
      } catch (const Error& e) {
        if (ends_the_job(e)) throw;
        end_chain(fmt::format("solve failed ({}); refinement ended", e.what()));
        return;
      }
      solved.after = solve::reprojection_stats(asset_, result_.framing, input.views, solved.pose);
      chain.renders = renderer_.render(asset_, solved.pose, result_.framing, result_.cameras, options_.render);
      r.silhouette_iou = silhouette_iou(chain.renders, masks_);
      r.image_distance = image_distance(chain.renders, blurred_targets_, masks_);
      r.max_joint_change_percent = max_joint_change_percent(asset_, chain.pose, solved.pose, diagonal_);
      r.reprojection_px = solved.after.mean_px;
      r.seconds = timer.seconds();
      spdlog::info("articulate: refinement round {}{}: {} correspondences ({} solved over), silhouette overlap "
                   "{:.4f}, largest joint move {:.2f} %, reprojection {:.2f} px",
                   round, from, r.correspondences, input.views.empty() ? 0 : solved.after.count, r.silhouette_iou,
                   r.max_joint_change_percent, r.reprojection_px);
      found.views = solved_over;
      chain.pose = solved.pose;
      chain.last_correspondences = r.correspondences;
      chain.ended = r.max_joint_change_percent < o.min_joint_change_percent;
      if (chain.ended && r.note.empty())
        r.note =
            fmt::format("converged: no joint moved more than {:.3g} % of the diagonal", o.min_joint_change_percent);
      candidates_.push_back({std::move(solved), std::move(found), result_.rounds.size()});
      result_.rounds.push_back(std::move(r));
    }
  }

  // The choice. Matches can be fitted by a wrong pose (a limb on the wrong side, a root slid along
  // the viewing rays) but the silhouette cannot, so only the poses whose render overlaps the
  // targets within `silhouette_margin` of the best overlap compete, and of those the one that
  // explains every round's matches best is kept. The rest pose competes too (its render is the
  // job's source render): a target at or near rest is not worth a pose fitted to wrong matches.
  void choose(const std::function<void(double, const std::string&)>& progress) {
    const RefineOptions& o = options_.refine;
    for (const Candidate& c : candidates_)
      result_.rounds[c.round].evidence_cost = evidence_cost(asset_, result_.framing, result_.cameras, evidence_,
                                                            c.solve.pose, o.evidence_scale_px);
    const double rest_iou = silhouette_iou(result_.source_renders, masks_);
    const double rest_image = image_distance(result_.source_renders, blurred_targets_, masks_);
    const double rest_cost = evidence_cost(asset_, result_.framing, result_.cameras, evidence_,
                                           asset::rest_pose(asset_.tree), o.evidence_scale_px);
    const double best = std::max(o.rest_candidate ? rest_iou : 0.0, best_iou());
    Candidate* chosen = nullptr;
    bool rest_chosen = false, any = false;
    double chosen_score = 0;
    const auto consider = [&](Candidate* which, double iou, double cost, double image) {
      const bool eligible = o.choice == RefineOptions::Choice::kSilhouette || iou >= best - o.silhouette_margin;
      const double score = o.choice == RefineOptions::Choice::kSilhouette ? -iou
                           : o.choice == RefineOptions::Choice::kImage    ? image
                                                                          : cost;
      if (eligible && (!any || score < chosen_score)) {
        any = true, chosen = which, rest_chosen = which == nullptr, chosen_score = score;
      }
    };
    for (Candidate& c : candidates_) {
      const RefineRound& r = result_.rounds[c.round];
      consider(&c, r.silhouette_iou, r.evidence_cost, r.image_distance);
    }
    if (o.rest_candidate) consider(nullptr, rest_iou, rest_cost, rest_image);
    if (rest_chosen) {
      result_.chosen_round = -1;
      // The correspondences reported are the last round's, over which the rest pose was judged.
      spdlog::info("articulate: kept the rest pose (silhouette overlap {:.4f}, evidence {:.1f}): no solved round "
                   "explains the targets better",
                   rest_iou, rest_cost);
      progress(1.0, "refinement kept the rest pose: no solved round explains the targets better");
      result_.solve = rest_result(asset_, std::move(candidates_.back().solve));
      result_.correspondences = std::move(candidates_.back().correspondences);
      return;
    }
    Candidate& kept = *chosen;
    const RefineRound& r = result_.rounds[kept.round];
    result_.chosen_round = static_cast<int>(kept.round);
    progress(1.0, fmt::format("refinement kept round {}{}", r.round, r.start.empty() ? "" : " from " + r.start));
    result_.solve = std::move(kept.solve);
    result_.correspondences = std::move(kept.correspondences);
  }

 private:
  struct Candidate {
    solve::SolveResult solve;
    keypoints::CorrespondenceResult correspondences;
    size_t round;  // its record in result.rounds
  };

  render::Renderer& renderer_;
  const asset::Asset& asset_;
  const std::vector<keypoints::TargetView>& targets_;
  const ArticulateOptions& options_;
  const keypoints::KeypointModels& models_;
  const CancellationToken& cancel_;
  ArticulateResult& result_;
  const std::vector<cv::Mat> masks_;
  const std::vector<cv::Mat> blurred_targets_;  // image_distance's side of the targets, blurred once
  const float diagonal_;
  std::vector<Candidate> candidates_;
  std::vector<keypoints::ViewCorrespondences> evidence_;  // every round of every chain
};

}  // namespace

std::vector<AlternativeStart> rolled_starts(const asset::Asset& asset) {
  const asset::Pose rest = asset::rest_pose(asset.tree);
  const Eigen::Vector3f size = asset::bounds(asset::posed_vertices(asset, rest)).size();
  // glTF is y-up: the body's long axis is the longer horizontal extent.
  const Eigen::Vector3f axis = size.x() >= size.z() ? Eigen::Vector3f::UnitX() : Eigen::Vector3f::UnitZ();
  std::vector<AlternativeStart> starts;
  for (const float degrees : {90.0f, -90.0f}) {
    const Eigen::Quaternionf roll(Eigen::AngleAxisf(degrees * static_cast<float>(M_PI) / 180.0f, axis));
    starts.push_back({fmt::format("the rest pose rolled {:+.0f}° about {}", degrees, axis.x() > 0 ? "x" : "z"),
                      asset::turned_on_floor(asset, rest, roll)});
  }
  return starts;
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
  Refinement refinement(renderer, asset, targets, options, models, cancel, result);
  std::vector<render::ViewImages> renders = refinement.add_first();

  // Progress: the main chain takes the first 70 % where alternative starts may follow it.
  const bool alternatives = o.max_rounds > 0 && o.rolled_starts;
  double share_from = 0, share = alternatives ? 0.7 : 1.0;
  const auto round_progress = [&](int round, const std::string& message) {
    progress(share_from + share * static_cast<double>(round - 1) / std::max(1, o.max_rounds), message);
  };
  Refinement::Chain main{"", result.solve.pose, std::move(renders)};
  refinement.run_rounds(main, o.max_rounds, o.loss_scales_px, round_progress);

  if (alternatives) {
    // Screened by the silhouette: chains start from the rolled starts whose render overlaps the
    // targets better than every round so far, or from both where every round overlaps poorly (a
    // side view cannot tell a roll to the left from one to the right). Each runs one round; only
    // the one whose round found the most matches goes on (the right side finds several times the
    // matches of the wrong one: a fallen body's visible side is where its texture is).
    const double best = refinement.best_iou();
    std::vector<Refinement::Chain> chains;
    for (AlternativeStart& start : rolled_starts(asset)) {
      cancel.throw_if_cancelled("articulate");
      auto start_renders = renderer.render(asset, start.pose, result.framing, result.cameras, options.render);
      const double iou = silhouette_iou(start_renders, refinement.masks());
      if (iou > best + o.start_margin || best < o.poor_overlap) {
        spdlog::info("articulate: refining from {} too: silhouette overlap {:.4f}, the best round's {:.4f}",
                     start.name, iou, best);
        chains.push_back({std::move(start.name), std::move(start.pose), std::move(start_renders)});
      }
    }
    share_from = 0.7, share = 0.3;
    for (auto& chain : chains) refinement.run_rounds(chain, 1, options.loss_scales_px, round_progress);
    const auto most = std::max_element(chains.begin(), chains.end(), [](const auto& a, const auto& b) {
      return a.last_correspondences < b.last_correspondences;
    });
    if (most != chains.end() && most->last_correspondences > 0)
      refinement.run_rounds(*most, o.max_rounds, o.loss_scales_px, round_progress);
  }
  refinement.choose(progress);
}

}  // namespace a3d::pipeline::detail
