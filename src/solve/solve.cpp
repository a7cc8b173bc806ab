#include "solve/solve.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <memory>

#include <ceres/ceres.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "asset/pose.h"
#include "core/error.h"
#include "solve/joint_selection.h"
#include "solve/reprojection_cost.h"
#include "solve/solve_rig.h"

namespace a3d::solve {
namespace {

using Clock = std::chrono::steady_clock;

bool finite(const Eigen::Vector2f& v) { return std::isfinite(v.x()) && std::isfinite(v.y()); }

void validate(const SolveInput& in, const SolveOptions& o) {
  if (!in.asset) invalid_argument("pose solve: no asset given");
  const asset::Asset& a = *in.asset;
  if (a.mesh.triangle_count() == 0) invalid_argument("pose solve: the asset has no skinned triangles");
  if (in.views.empty()) invalid_argument("pose solve: no views given");
  if (!(in.framing.scale > 0) || !std::isfinite(in.framing.scale) || !in.framing.offset.allFinite())
    invalid_argument("pose solve: framing (scale {}) is not finite and positive", in.framing.scale);
  if (!(o.loss_scale_px > 0) || !std::isfinite(o.loss_scale_px))
    invalid_argument("pose solve: robust loss scale {} px must be positive", o.loss_scale_px);
  if (!(o.prior_weight >= 0) || !std::isfinite(o.prior_weight))
    invalid_argument("pose solve: prior weight {} must be finite and ≥ 0", o.prior_weight);
  if (!(o.root_rotation_scale > 0) || !std::isfinite(o.root_rotation_scale))
    invalid_argument("pose solve: root rotation scale {} must be positive", o.root_rotation_scale);
  if (!(o.translation_prior_weight >= 0) || !std::isfinite(o.translation_prior_weight))
    invalid_argument("pose solve: translation prior weight {} must be finite and ≥ 0", o.translation_prior_weight);
  if (!(o.attachment_prior_weight >= 0) || !std::isfinite(o.attachment_prior_weight))
    invalid_argument("pose solve: attachment prior weight {} must be finite and ≥ 0", o.attachment_prior_weight);
  if (!(o.attachment_max_distance >= 0) || !std::isfinite(o.attachment_max_distance))
    invalid_argument("pose solve: attachment distance {} (framed units) must be finite and ≥ 0", o.attachment_max_distance);
  if (!(o.first_stage_prior_scale > 0) || !std::isfinite(o.first_stage_prior_scale))
    invalid_argument("pose solve: first-stage prior scale {} must be finite and positive", o.first_stage_prior_scale);
  if (!(o.first_stage_exit_scale >= 0) || !(o.first_stage_exit_scale <= 1))
    invalid_argument("pose solve: first-stage exit scale {} must be in [0, 1]", o.first_stage_exit_scale);
  if (!(o.min_mean_squared_change_px2 >= 0) || !std::isfinite(o.min_mean_squared_change_px2))
    invalid_argument("pose solve: minimum mean squared change {} px² must be finite and ≥ 0", o.min_mean_squared_change_px2);
  if (!(o.second_stage_min_scale_change >= 1) || !std::isfinite(o.second_stage_min_scale_change))
    invalid_argument("pose solve: second-stage minimum scale change {} must be finite and ≥ 1",
                     o.second_stage_min_scale_change);
  if (!(o.nominal_noise_px > 0) || !std::isfinite(o.nominal_noise_px))
    invalid_argument("pose solve: nominal noise {} px must be positive", o.nominal_noise_px);
  if (!(o.prior_scale_min > 0) || !(o.prior_scale_max >= o.prior_scale_min) || !std::isfinite(o.prior_scale_max))
    invalid_argument("pose solve: prior scale range [{}, {}] must be positive and ordered", o.prior_scale_min,
                     o.prior_scale_max);
  if (o.max_iterations < 1) invalid_argument("pose solve: max_iterations {} must be ≥ 1", o.max_iterations);
  if (!(o.max_time_s > 0)) invalid_argument("pose solve: max_time_s {} must be positive", o.max_time_s);
  if (!(o.stop_at_rms_px >= 0) || !std::isfinite(o.stop_at_rms_px))
    invalid_argument("pose solve: stop_at_rms_px {} must be finite and ≥ 0", o.stop_at_rms_px);
  if (o.threads < 1) invalid_argument("pose solve: threads {} must be ≥ 1", o.threads);
  size_t total = 0;
  const size_t tris = a.mesh.triangle_count();
  for (size_t v = 0; v < in.views.size(); ++v) {
    const render::Camera& cam = in.views[v].camera;
    if (!cam.world_to_camera.allFinite() || !(cam.fov_y_deg > 0 && cam.fov_y_deg < 180) ||
        cam.width <= 0 || cam.height <= 0)
      invalid_argument("pose solve: view {} has an invalid camera (non-finite pose, fov {} or size {}x{})",
                       v, cam.fov_y_deg, cam.width, cam.height);
    const auto& cs = in.views[v].correspondences;
    for (size_t i = 0; i < cs.size(); ++i) {
      const Correspondence& c = cs[i];
      if (c.point.triangle >= tris)
        invalid_argument("pose solve: view {} correspondence {}: triangle {} is out of range (the mesh has {} triangles)",
                         v, i, c.point.triangle, tris);
      if (!std::isfinite(c.point.b1) || !std::isfinite(c.point.b2) || c.point.b1 < -1e-4f ||
          c.point.b2 < -1e-4f || c.point.b1 + c.point.b2 > 1.0001f)
        invalid_argument("pose solve: view {} correspondence {}: barycentrics ({}, {}) are not a point of the triangle",
                         v, i, c.point.b1, c.point.b2);
      if (!finite(c.target))
        invalid_argument("pose solve: view {} correspondence {}: target pixel ({}, {}) is not finite", v,
                         i, c.target.x(), c.target.y());
      if (!std::isfinite(c.confidence) || c.confidence < 0)
        invalid_argument("pose solve: view {} correspondence {}: confidence {} must be finite and ≥ 0", v,
                         i, c.confidence);
      if (c.confidence > 0) ++total;
    }
  }
  if (total == 0) invalid_argument("pose solve: no correspondences with positive confidence in any view");
}

std::unique_ptr<ceres::LossFunction> make_loss(const SolveOptions& o) {
  switch (o.loss) {
    case RobustLoss::kNone: return nullptr;
    case RobustLoss::kHuber: return std::make_unique<ceres::HuberLoss>(o.loss_scale_px);
    case RobustLoss::kCauchy: return std::make_unique<ceres::CauchyLoss>(o.loss_scale_px);
  }
  return nullptr;
}

ceres::LinearSolverType linear_solver(LinearSolver s, int unknowns) {
  switch (s) {
    case LinearSolver::kAuto:
      return linear_solver(unknowns <= kAutoDenseMaxUnknowns ? LinearSolver::kDenseNormalCholesky
                                                             : LinearSolver::kSparseNormalCholesky,
                           unknowns);
    case LinearSolver::kDenseNormalCholesky: return ceres::DENSE_NORMAL_CHOLESKY;
    case LinearSolver::kDenseQr: return ceres::DENSE_QR;
    case LinearSolver::kSparseNormalCholesky:
      // A Ceres built without a sparse library still solves, densely.
      if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ||
          ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE))
        return ceres::SPARSE_NORMAL_CHOLESKY;
      return ceres::DENSE_NORMAL_CHOLESKY;
  }
  return ceres::DENSE_NORMAL_CHOLESKY;
}

// Per-iteration progress and cooperative cancellation.
class IterationReporter final : public ceres::IterationCallback {
 public:
  IterationReporter(const CancellationToken& cancel, const ProgressFn& progress, int total,
                    bool verbose)
      : cancel_(cancel), progress_(progress), total_(total), verbose_(verbose), clock_("solve") {}
  // Iterations of a later stage continue the count of the earlier ones.
  void set_offset(int offset) { offset_ = offset; }
  // Asked after every accepted step (the parameter blocks then hold it): true ends the stage.
  void set_stop_rule(std::function<bool(const ceres::IterationSummary&)> rule) { stop_rule_ = std::move(rule); }
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    const int iteration = offset_ + s.iteration;
    if (verbose_)
      spdlog::info("solve: iteration {} cost {:.6g} step {} |gradient| {:.3g}", iteration, s.cost,
                   s.step_is_successful ? "accepted" : "rejected", s.gradient_max_norm);
    if (progress_) {
      ProgressEvent e = clock_.event(iteration, total_, "iteration");
      e.metrics["cost"] = s.cost;
      e.metrics["gradient_max_norm"] = s.gradient_max_norm;
      progress_(e);
    }
    if (cancel_.cancelled()) return ceres::SOLVER_ABORT;
    if (stop_rule_ && s.iteration > 0 && s.step_is_successful && stop_rule_(s))
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const CancellationToken& cancel_;
  const ProgressFn& progress_;
  int total_;
  int offset_ = 0;
  bool verbose_;
  StageClock clock_;
  std::function<bool(const ceres::IterationSummary&)> stop_rule_;
};

// Keeps the shared joint frames current: Ceres calls this before it evaluates residuals at a new
// point, with the candidate already written into the parameter blocks.
class FrameUpdater final : public ceres::EvaluationCallback {
 public:
  FrameUpdater(const SolveRig& rig, JointFrames& frames, std::vector<const double*> quaternions)
      : rig_(rig), frames_(frames), quaternions_(std::move(quaternions)) {}
  void PrepareForEvaluation(bool /*evaluate_jacobians*/, bool new_evaluation_point) override {
    if (new_evaluation_point) update();
  }
  void update() { frames_.update(rig_, quaternions_.data()); }

 private:
  const SolveRig& rig_;
  JointFrames& frames_;
  std::vector<const double*> quaternions_;
};

struct Block {
  int view;
  int index;
  ReprojectionCost* cost;  // owned by the problem
  std::vector<double*> parameters;
};

}  // namespace

ResidualStats summarize_errors(std::vector<double> e) {
  ResidualStats s;
  s.count = static_cast<int>(e.size());
  if (e.empty()) return s;
  std::sort(e.begin(), e.end());
  double sum = 0, sq = 0;
  for (double x : e) sum += x, sq += x * x;
  s.mean_px = sum / e.size();
  s.rms_px = std::sqrt(sq / e.size());
  s.median_px = e.size() % 2 ? e[e.size() / 2] : 0.5 * (e[e.size() / 2 - 1] + e[e.size() / 2]);
  s.p90_px = e[std::min(e.size() - 1, static_cast<size_t>(std::ceil(0.9 * e.size())) - 1)];
  s.max_px = e.back();
  return s;
}

ResidualStats reprojection_stats(const asset::Asset& asset, const render::Framing& framing,
                                 const std::vector<ViewObservations>& views,
                                 const asset::Pose& pose) {
  const std::vector<Eigen::Vector3f> verts = asset::posed_vertices(asset, pose);
  std::vector<double> errors;
  for (const ViewObservations& v : views) {
    for (const Correspondence& c : v.correspondences) {
      if (c.point.triangle >= asset.mesh.triangle_count())
        invalid_argument("triangle {} is out of range (the mesh has {} triangles)", c.point.triangle,
                         asset.mesh.triangle_count());
      const uint32_t* tri = &asset.mesh.indices[3 * c.point.triangle];
      const Eigen::Vector3f p = (1 - c.point.b1 - c.point.b2) * verts[tri[0]] +
                                c.point.b1 * verts[tri[1]] + c.point.b2 * verts[tri[2]];
      errors.push_back((v.camera.project(framing.apply(p)) - c.target).cast<double>().norm());
    }
  }
  return summarize_errors(std::move(errors));
}

SolveResult solve_pose(const SolveInput& in, const SolveOptions& o, const CancellationToken& cancel,
                       const ProgressFn& progress) {
  const auto t0 = Clock::now();
  validate(in, o);
  const asset::Asset& asset = *in.asset;
  cancel.throw_if_cancelled("pose solve");
  const asset::Pose base = in.initial ? *in.initial : asset::rest_pose(asset.tree);
  if (base.local.size() != asset.tree.nodes.size())
    invalid_argument("pose solve: initial pose has {} node transforms, the asset has {} nodes",
                     base.local.size(), asset.tree.nodes.size());
  const std::vector<int> free_joints = resolve_free_joints(asset.skeleton, o.free_joints);
  const SolveRig rig(asset, base, free_joints);
  const auto& free = rig.free_joints();

  // Parameter storage: Eigen-order quaternions, per-view θ, translation.
  std::vector<std::array<double, 4>> quats(free.size());
  for (size_t c = 0; c < free.size(); ++c) {
    const Eigen::Quaterniond& q = free[c].initial;
    quats[c] = {q.x(), q.y(), q.z(), q.w()};
  }
  std::vector<std::array<double, 3>> thetas(in.views.size(), {0, 0, 0});
  std::vector<std::array<double, 3>> translations(rig.roots().size(), {0, 0, 0});

  std::vector<ViewProjection> projections;
  for (const ViewObservations& v : in.views)
    projections.push_back(ViewProjection::from(v.camera, in.framing, o.root_rotation_scale));

  JointFrames frames;
  std::vector<const double*> quaternion_blocks;
  for (const auto& q : quats) quaternion_blocks.push_back(q.data());
  FrameUpdater frame_updater(rig, frames, std::move(quaternion_blocks));
  frame_updater.update();

  ceres::Problem::Options po;
  po.evaluation_callback = &frame_updater;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  const std::unique_ptr<ceres::LossFunction> loss = make_loss(o);
  ceres::EigenQuaternionManifold quaternion_manifold;

  std::vector<Block> blocks;
  std::vector<bool> joint_used(free.size(), false), view_used(in.views.size(), false);
  for (size_t v = 0; v < in.views.size(); ++v) {
    const auto& cs = in.views[v].correspondences;
    for (size_t i = 0; i < cs.size(); ++i) {
      const Correspondence& c = cs[i];
      if (c.confidence == 0) continue;
      PointModel pm = rig.point(c.point);
      Block b{static_cast<int>(v), static_cast<int>(i), nullptr, {}};
      for (int k : pm.chain) b.parameters.push_back(quats[k].data()), joint_used[k] = true;
      if (o.per_view_root_rotation) b.parameters.push_back(thetas[v].data());
      if (o.solve_translation)
        for (const auto& [root, weight] : pm.root_weights) b.parameters.push_back(translations[root].data());
      b.cost = new ReprojectionCost(&rig, std::move(pm), &projections[v], c.target.cast<double>(),
                                    std::sqrt(static_cast<double>(c.confidence)),
                                    o.per_view_root_rotation, o.solve_translation, &frames);
      // Reject a start where a point cannot be projected: Ceres would only say "invalid".
      double r[2];
      if (!b.cost->Evaluate(b.parameters.data(), r, nullptr)) {
        delete b.cost;
        invalid_argument("pose solve: view {} correspondence {}: the point is behind the camera at the start pose", v, i);
      }
      problem.AddResidualBlock(b.cost, loss.get(), b.parameters);
      view_used[v] = true;
      blocks.push_back(std::move(b));
    }
  }
  if (blocks.empty()) invalid_argument("pose solve: no correspondences with positive confidence in any view");

  const double sqrt_prior = std::sqrt(o.prior_weight);
  std::vector<RotationPriorCost*> rotation_priors;  // owned by the problem
  std::vector<VectorPriorCost*> vector_priors;
  int rotation_blocks = 0;
  for (size_t c = 0; c < free.size(); ++c) {
    if (!joint_used[c]) continue;  // moves no observed point: keep it at the start pose
    problem.SetManifold(quats[c].data(), &quaternion_manifold);
    if (sqrt_prior > 0) {
      rotation_priors.push_back(new RotationPriorCost(sqrt_prior));
      problem.AddResidualBlock(rotation_priors.back(), nullptr, quats[c].data());
    }
    ++rotation_blocks;
  }
  std::vector<AttachmentCost*> attachments;  // owned by the problem
  if (o.solve_translation && o.attachment_prior_weight > 0 && rig.roots().size() > 1) {
    for (const SolveRig::RootAttachment& a : rig.root_attachments(o.attachment_max_distance / in.framing.scale, o.attachments_on_rest)) {
      attachments.push_back(new AttachmentCost(a, &frames, in.framing.scale, std::sqrt(o.attachment_prior_weight), true));
      std::vector<double*> blocks;
      for (int c : attachments.back()->quaternion_blocks()) blocks.push_back(quats[c].data());
      for (int r : attachments.back()->translation_blocks()) blocks.push_back(translations[r].data());
      // A joint no correspondence moves has no other term: it keeps its start rotation. A root
      // translation stays free (an unseen hoof is carried by its leg) under the translation
      // prior added below.
      std::vector<double*> unobserved;
      for (int c : attachments.back()->quaternion_blocks())
        if (!problem.HasParameterBlock(quats[c].data())) unobserved.push_back(quats[c].data());
      problem.AddResidualBlock(attachments.back(), nullptr, blocks);
      for (double* b : unobserved) problem.SetParameterBlockConstant(b);
    }
  }
  if (o.solve_translation && o.translation_prior_weight > 0) {
    const double sqrt_translation_prior = std::sqrt(o.translation_prior_weight) * in.framing.scale;
    for (auto& t : translations)
      if (problem.HasParameterBlock(t.data())) {
        vector_priors.push_back(new VectorPriorCost(sqrt_translation_prior));
        problem.AddResidualBlock(vector_priors.back(), nullptr, t.data());
      }
  }
  if (o.per_view_root_rotation) {
    for (size_t v = 0; v < in.views.size(); ++v)
      if (view_used[v] && sqrt_prior > 0) {
        vector_priors.push_back(new VectorPriorCost(sqrt_prior));
        problem.AddResidualBlock(vector_priors.back(), nullptr, thetas[v].data());
      }
  }

  // Outside a Ceres evaluation the frames may belong to the last candidate, not the solution.
  auto pixel_errors = [&](std::vector<std::vector<float>>* per_view) {
    frame_updater.update();
    std::vector<double> errors;
    if (per_view) {
      per_view->assign(in.views.size(), {});
      for (size_t v = 0; v < in.views.size(); ++v)
        (*per_view)[v].assign(in.views[v].correspondences.size(), std::nanf(""));
    }
    for (const Block& b : blocks) {
      double r[2];
      if (!b.cost->Evaluate(b.parameters.data(), r, nullptr)) {
        errors.push_back(std::numeric_limits<double>::infinity());
        continue;
      }
      const float conf = in.views[b.view].correspondences[b.index].confidence;
      const double e = std::hypot(r[0], r[1]) / std::sqrt(static_cast<double>(conf));
      errors.push_back(e);
      if (per_view) (*per_view)[b.view][b.index] = static_cast<float>(e);
    }
    return errors;
  };

  SolveResult result;
  result.setup_s = std::chrono::duration<double>(Clock::now() - t0).count();
  result.free_joints = free_joints;
  result.before = summarize_errors(pixel_errors(nullptr));

  int unknowns = 0;
  {
    std::vector<double*> parameter_blocks;
    problem.GetParameterBlocks(&parameter_blocks);
    for (double* p : parameter_blocks) unknowns += problem.ParameterBlockTangentSize(p);
  }
  const double residual_dims = 2.0 * static_cast<double>(blocks.size());
  const double fitted_share = o.correct_noise_for_fitted_unknowns ? std::min(0.5, unknowns / residual_dims) : 0.0;
  ceres::Solver::Options so;
  so.linear_solver_type = linear_solver(o.linear_solver, unknowns);
  result.linear_solver = ceres::LinearSolverTypeToString(so.linear_solver_type);
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.max_num_iterations = o.max_iterations;
  so.max_solver_time_in_seconds = o.max_time_s;
  so.num_threads = o.threads;
  // Relative cost change 1e-6: noisy problems plateau at the noise floor and stop there, while
  // exact ones keep converging quadratically until the parameter tolerance.
  so.function_tolerance = 1e-6;
  so.parameter_tolerance = 1e-9;
  so.gradient_tolerance = 1e-12;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  IterationReporter reporter(cancel, progress, o.max_iterations * (o.adapt_prior_to_noise ? 2 : 1), o.verbose_log);
  so.callbacks.push_back(&reporter);

  auto run_stage = [&](ceres::Solver::Summary* summary) {
    ceres::Solve(so, &problem, summary);
    cancel.throw_if_cancelled("pose solve");
    if (summary->termination_type == ceres::FAILURE || summary->termination_type == ceres::USER_FAILURE)
      internal_error("pose solve failed: {}", summary->message);
  };
  ceres::Solver::Summary first, summary;
  const bool two_stages = o.adapt_prior_to_noise && (!rotation_priors.empty() || !vector_priors.empty() || !attachments.empty());
  std::vector<double> rotation_sqrt_weights, vector_sqrt_weights, attachment_sqrt_weights;  // the nominal ones
  for (RotationPriorCost* p : rotation_priors) rotation_sqrt_weights.push_back(p->sqrt_weight());
  for (VectorPriorCost* p : vector_priors) vector_sqrt_weights.push_back(p->sqrt_weight());
  for (AttachmentCost* p : attachments) attachment_sqrt_weights.push_back(p->sqrt_weight());
  auto scale_priors = [&](double scale) {
    const double sqrt_scale = std::sqrt(scale);
    for (size_t i = 0; i < rotation_priors.size(); ++i) rotation_priors[i]->set_sqrt_weight(sqrt_scale * rotation_sqrt_weights[i]);
    for (size_t i = 0; i < vector_priors.size(); ++i) vector_priors[i]->set_sqrt_weight(sqrt_scale * vector_sqrt_weights[i]);
    for (size_t i = 0; i < attachments.size(); ++i) attachments[i]->set_sqrt_weight(sqrt_scale * attachment_sqrt_weights[i]);
  };
  // σ̂ from the current residuals (the median residual norm of 2D Gaussian noise with σ per
  // coordinate is σ·sqrt(2 ln 2); the median ignores a minority of outliers) and the prior scale
  // it implies.
  auto measure_noise = [&](double* sigma) {
    *sigma = summarize_errors(pixel_errors(nullptr)).median_px / std::sqrt(2.0 * std::log(2.0)) /
             std::sqrt(1.0 - fitted_share);
    const double ratio = *sigma / o.nominal_noise_px;
    return std::clamp(ratio * ratio, o.prior_scale_min, o.prior_scale_max);
  };
  const double first_scale = two_stages ? o.first_stage_prior_scale : 1.0;
  // Ceres' cost is ½Σρ(r²), so a step moves the mean squared pixel error by about 2Δcost/N.
  const double min_cost_change = 0.5 * o.min_mean_squared_change_px2 * static_cast<double>(blocks.size());
  // The rules that read the accepted iterate need it in the parameter blocks.
  const bool stop_at_rms = o.stop_at_rms_px > 0;
  bool reached_rms = false;
  auto polished = [&](const ceres::IterationSummary& s) {
    if (stop_at_rms && summarize_errors(pixel_errors(nullptr)).rms_px <= o.stop_at_rms_px) return reached_rms = true;
    return s.cost_change < min_cost_change;
  };
  bool noise_rule_fired = false;
  if (two_stages) {
    scale_priors(first_scale);
    // The first stage only has to land in the right basin and measure the noise; the second polishes.
    so.function_tolerance = 1e-4;
    so.update_state_every_iteration = true;  // the noise rule reads the accepted iterate
    reporter.set_stop_rule([&](const ceres::IterationSummary& s) {
      if (polished(s)) return true;
      double sigma = 0;
      noise_rule_fired = o.first_stage_exit_scale > 0 &&
                         measure_noise(&sigma) < o.first_stage_exit_scale * first_scale;
      return noise_rule_fired;
    });
  } else {
    so.update_state_every_iteration = stop_at_rms;
    reporter.set_stop_rule(polished);
  }
  const auto stage1_start = Clock::now();
  run_stage(&first);
  result.stage_s[0] = std::chrono::duration<double>(Clock::now() - stage1_start).count();
  result.first_stage_ended_early = noise_rule_fired;
  reporter.set_stop_rule(polished);
  so.function_tolerance = 1e-6;
  so.update_state_every_iteration = stop_at_rms;
  int iterations = static_cast<int>(first.iterations.size()) - 1;
  const double remaining_s = o.max_time_s - std::chrono::duration<double>(Clock::now() - t0).count();
  summary = first;
  result.prior_scale = first_scale;
  if (two_stages && remaining_s > 0 && !reached_rms) {
    const double scale = measure_noise(&result.estimated_noise_px);
    const bool worth_it = std::max(scale / first_scale, first_scale / scale) >= o.second_stage_min_scale_change;
    if (worth_it) {
      result.prior_scale = scale;
      scale_priors(scale);
      so.max_solver_time_in_seconds = remaining_s;
      reporter.set_offset(iterations);
      const auto stage2_start = Clock::now();
      run_stage(&summary);
      result.stage_s[1] = std::chrono::duration<double>(Clock::now() - stage2_start).count();
      iterations += static_cast<int>(summary.iterations.size()) - 1;
      result.second_stage_run = true;
    }
  }

  std::vector<Eigen::Quaterniond> q(free.size());
  for (size_t c = 0; c < free.size(); ++c)
    q[c] = Eigen::Quaterniond(quats[c][3], quats[c][0], quats[c][1], quats[c][2]).normalized();
  std::vector<Eigen::Vector3d> t;
  for (const auto& tr : translations) t.emplace_back(tr[0], tr[1], tr[2]);
  result.pose = rig.pose(q, t);
  result.root_joints = rig.roots();
  for (const auto& v : t) result.root_translations.push_back(v.cast<float>());
  result.joint_rotations.resize(asset.skeleton.joints.size());
  for (size_t j = 0; j < asset.skeleton.joints.size(); ++j)
    result.joint_rotations[j] = result.pose.local[asset.skeleton.joints[j].node].rotation;
  for (size_t v = 0; v < in.views.size(); ++v) {
    Eigen::Vector3d phi = Eigen::Vector3d::Zero();
    if (o.per_view_root_rotation)
      phi = o.root_rotation_scale * Eigen::Vector3d(thetas[v][0], thetas[v][1], thetas[v][2]);
    result.view_root_rotations.push_back(Eigen::Quaterniond(rotation_from_vector(phi)).cast<float>());
  }
  result.after = summarize_errors(pixel_errors(&result.final_errors_px));
  result.iterations = iterations;
  result.initial_cost = first.initial_cost;
  result.final_cost = summary.final_cost;
  result.termination = std::string(ceres::TerminationTypeToString(summary.termination_type)) + ": " +
                       (reached_rms ? fmt::format("the reprojection rms reached {:g} px", o.stop_at_rms_px)
                        : summary.termination_type == ceres::USER_SUCCESS
                            ? fmt::format("the last step moved the mean squared pixel error by less than {:g} px²",
                                          o.min_mean_squared_change_px2)
                            : summary.message);
  // A stop rule's end (USER_SUCCESS) is convergence by this solve's own criterion.
  result.converged = summary.termination_type == ceres::CONVERGENCE || summary.termination_type == ceres::USER_SUCCESS;
  result.stopped_at_rms = reached_rms;
  result.time_s = std::chrono::duration<double>(Clock::now() - t0).count();
  spdlog::info("solve: {} free joints ({} observed), {} correspondences in {} views: rms {:.3f} → {:.3f} px, "
               "noise σ̂ {:.2f} px → prior ×{:.3g}, {} iterations, {:.1f} ms ({}, {})",
               free.size(), rotation_blocks, blocks.size(), in.views.size(), result.before.rms_px,
               result.after.rms_px, result.estimated_noise_px, result.prior_scale, result.iterations, 1e3 * result.time_s, result.linear_solver,
               ceres::TerminationTypeToString(summary.termination_type));
  return result;
}

}  // namespace a3d::solve
