// The multi-view keypoint pose solve: per-joint rotations (shared by all views) that make surface
// points of the skinned mesh project onto their 2D targets in every view, solved with Ceres.
//
// Model (docs/solve.md, "Model"): a free joint's local transform becomes T·(R_rest·Q)·S with Q
// a unit quaternion on Ceres' EigenQuaternionManifold (identity = rest rotation); the point is
// skinned by LBS through FK, optionally moved by per-root translations, put into the unit cube by
// the Framing, optionally rotated by the view's own root rotation about the cube centre (the
// paper's safeguard against generator misalignment), and projected with the view's Camera.
// Residual per correspondence: sqrt(confidence)·(pixel − target), under a robust loss in pixels.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "asset/model.h"
#include "core/progress.h"
#include "render/camera.h"

namespace a3d::solve {

struct Correspondence {
  asset::SurfacePoint point;  // on the asset's SkinnedMesh
  Eigen::Vector2f target;     // pixel in this view (camera.h convention)
  float confidence = 1.0f;    // ≥ 0; weights the squared residual
};

struct ViewObservations {
  render::Camera camera;
  std::vector<Correspondence> correspondences;
};

enum class RobustLoss { kNone, kHuber, kCauchy };

// Each correspondence touches only the ~5–15 free joints above its triangle, so JᵀJ is mostly
// empty: on a big rig forming it block-sparsely costs a fraction of the dense product. On a small
// one (a few dozen unknowns) the sparse solver's fixed cost per iteration (symbolic analysis,
// supernode bookkeeping) outweighs the saving, so kAuto goes dense there
// (benchmarks/solve/REPORT.md has the numbers).
enum class LinearSolver { kAuto, kSparseNormalCholesky, kDenseNormalCholesky, kDenseQr };

// kAuto's crossover: dense normal equations up to this many tangent-space unknowns.
inline constexpr int kAutoDenseMaxUnknowns = 120;

struct SolveOptions {
  // Joint names and groups: "all", "all_but_root" (the default when empty), "legs", "head",
  // "tail". A group takes the matching joints and their descendants. Unknown names are errors.
  std::vector<std::string> free_joints;
  RobustLoss loss = RobustLoss::kCauchy;
  double loss_scale_px = 4.0;
  // Weight of the pull of every free rotation toward rest: residual sqrt(w)·(rotation vector),
  // i.e. one radian costs as much as a w-pixel² reprojection error. 10 at the nominal noise below
  // (1 and 30 measured worse on the quaternius recovery frames, benchmarks/solve/REPORT.md).
  double prior_weight = 10.0;
  // One rotation per view about the framed centre, φ_v = scale·θ_v, with θ_v under the same
  // prior as the joints, so a view's rotation costs 1/scale² as much as a joint's.
  bool per_view_root_rotation = false;
  double root_rotation_scale = 0.1;
  // A world-space translation per skeleton root joint: the global translation for a single-rooted
  // rig; rigs whose feet hang off separate IK roots (quaternius) get one per IK root too.
  bool solve_translation = false;
  // Pull of every root translation toward its start: residual sqrt(w)·(framed translation), the
  // framed unit being the cube the cameras look at. Without it a root seen by a few points (an IK
  // foot with 2–3 correspondences, each in one view) can slide along the viewing rays unchecked.
  // At 1e3 a tenth of the cube costs 10 px², negligible for a root that many points pin down.
  double translation_prior_weight = 1e3;
  // Pull of every secondary skeleton root (an IK controller) toward the end of the limb it hangs
  // from (SolveRig::root_attachments: the nearest skinned joint of the main root's tree, within
  // `attachment_max_distance` framed units, i.e. that share of the cube the cameras look at, in
  // the start pose): residual sqrt(w)·(framed gap). A hoof seen by a handful of points is
  // otherwise placed by the translation prior alone, i.e. left at rest while its leg moves; an IK
  // rig keeps the limb's end on its controller, so the gap is ~0 in every pose the rig can take
  // (0.03–0.5 % of the diagonal on the quaternius clips). Needs solve_translation; 0 turns it off.
  // 1e4 (0.03 of the cube costs 9 px²): 3e3 and 1e5 measured worse (benchmarks/solve/REPORT.md).
  double attachment_prior_weight = 1e4;
  double attachment_max_distance = 0.3;
  // Attachments chosen and anchored on the rest pose instead of the start pose. A refinement
  // round starts from the previous round's pose; where that pose already left a hoof away from
  // its IK controller, the start-pose attachment keeps that gap or, beyond the distance, drops
  // the attachment, and the mesh between them tears. On the rest pose, half as many benchmark
  // frames tear but the joints land slightly worse (benchmarks/pipeline/REPORT.md, session 11),
  // so it is off until a rigid-follow model of the IK roots replaces both.
  bool attachments_on_rest = false;
  // Noise-adaptive priors (MAP with the pixel noise estimated from the data): the priors above
  // are tuned for `nominal_noise_px` (σ per image coordinate). After a first solve, σ is estimated
  // robustly from the median residual, every prior weight is scaled by (σ̂/nominal)², clamped to
  // [prior_scale_min, prior_scale_max], and the solve continues from the first result. Exact
  // correspondences thus end nearly unregularised (no pull toward rest biasing the pose), noisy
  // ones keep the pull that stops weakly seen joints from fitting the noise.
  bool adapt_prior_to_noise = true;
  double nominal_noise_px = 2.0;
  // The residuals of a fit are smaller than the noise: p fitted unknowns absorb p of the n
  // residual dimensions, so σ̂ from them is low by about sqrt(1 − p/n) (≈ 0.9 for 140 unknowns
  // on 400 points, i.e. σ̂ 1.8 px at 2 px true noise). When set, σ̂ is divided by that factor
  // (with p/n capped at ½).
  bool correct_noise_for_fitted_unknowns = true;
  double prior_scale_min = 1e-3, prior_scale_max = 4.0;
  // Factor on every prior weight in the first stage only (1 = nominal).
  double first_stage_prior_scale = 1.0;
  // Stopping the stages where more iterations cannot change the answer. The first stage exists
  // to land in the basin and measure the noise; once an accepted iterate's residuals already
  // imply a prior scale below `first_stage_exit_scale` × the first stage's (the data are far
  // cleaner than nominal: exact correspondences), the second stage will relax the priors anyway,
  // so the first ends there (0 = never). And when the measured scale is within a factor
  // `second_stage_min_scale_change` of the first stage's, the second stage would re-solve nearly
  // the same objective (the factor is about twice the spread of σ̂² from a few hundred
  // residuals), so it is skipped and the first stage's result stands (1 = always run it).
  double first_stage_exit_scale = 0.01;
  double second_stage_min_scale_change = 1.25;
  // Every stage also ends once an accepted step moved the mean squared pixel error by less than
  // this (px²): 1e-6 is a thousandth of a pixel, squared, far below what correspondences
  // measured on 256-px images can resolve; exact data then stop at ~1e-3 px rms instead of
  // polishing to 1e-5 (0 = only Ceres' own tolerances).
  double min_mean_squared_change_px2 = 1e-6;
  // End the solve as soon as an accepted step's reprojection rms (unweighted, over every
  // correspondence) is at most this many pixels, skipping what is left of both stages (0 = off).
  // For callers that need only a given accuracy, and for timing the solve to the same error as
  // another optimiser (the Adam baseline has the same rule).
  double stop_at_rms_px = 0;
  int max_iterations = 100;  // per stage
  double max_time_s = 10.0;
  LinearSolver linear_solver = LinearSolver::kAuto;
  int threads = 1;
  bool verbose_log = false;  // one spdlog line per iteration
};

struct SolveInput {
  const asset::Asset* asset = nullptr;
  render::Framing framing;                // world → the unit cube the cameras look at
  std::vector<ViewObservations> views;
  const asset::Pose* initial = nullptr;   // start pose; nullptr = rest
};

struct ResidualStats {
  int count = 0;
  double mean_px = 0, median_px = 0, rms_px = 0, p90_px = 0, max_px = 0;
};

struct SolveResult {
  asset::Pose pose;                 // the posed asset (save with asset::save_posed_glb)
  std::vector<int> free_joints;     // skin-joint indices that were optimised
  // Per skin joint: its local rotation (rest rotation where the joint was not free).
  std::vector<Eigen::Quaternionf> joint_rotations;
  std::vector<Eigen::Quaternionf> view_root_rotations;  // identity when the option is off
  std::vector<int> root_joints;                   // skin joints without a parent joint
  std::vector<Eigen::Vector3f> root_translations;  // per root joint, world units; zero when off
  ResidualStats before, after;       // unweighted pixel distances over every correspondence
  std::vector<std::vector<float>> final_errors_px;  // [view][correspondence]
  int iterations = 0;                // both stages
  double estimated_noise_px = 0;     // σ̂ after the first stage (0 when not adapted)
  double prior_scale = 1;            // factor the final stage applied to every prior weight
  bool first_stage_ended_early = false;  // first_stage_exit_scale fired
  bool second_stage_run = false;         // false when skipped (or adaptation off)
  bool stopped_at_rms = false;           // SolveOptions::stop_at_rms_px ended the solve
  double time_s = 0;
  double setup_s = 0;                // validation, point models, problem assembly
  double stage_s[2] = {0, 0};        // Ceres time of each stage (second 0 when not run)
  double initial_cost = 0, final_cost = 0;
  std::string termination;           // Ceres' termination type and message
  std::string linear_solver;         // the Ceres linear solver used (kAuto's choice)
  bool converged = false;
};

// Throws a3d::Error: kInvalidArgument for bad input (no correspondences, non-finite values,
// triangle out of range, unknown joint names, points behind a camera), kCancelled /
// kDeadlineExceeded when the token fires (checked every iteration).
SolveResult solve_pose(const SolveInput& input, const SolveOptions& options = {},
                       const CancellationToken& cancel = {}, const ProgressFn& progress = {});

// The pixel error of every correspondence under `pose` (no per-view rotation): what the solve
// reports as `before`/`after`, for callers that want to score a pose of their own.
ResidualStats reprojection_stats(const asset::Asset& asset, const render::Framing& framing,
                                 const std::vector<ViewObservations>& views,
                                 const asset::Pose& pose);

ResidualStats summarize_errors(std::vector<double> errors_px);

}  // namespace a3d::solve
