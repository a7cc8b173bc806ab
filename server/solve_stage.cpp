// The SolvePose stage: the Ceres multi-view pose solve (src/solve) behind the Stage interface.
// Views are the request's ViewSet (the cameras a Render of the same request used) and the
// correspondences name surface points of the rest mesh with their target pixels per view; every
// solver iteration is one progress event.
#include <cmath>
#include <map>

#include "core/error.h"
#include "server/asset_store.h"
#include "server/solve_stage.h"
#include "server/stage_views.h"
#include "solve/solve.h"

namespace a3d::server {
namespace {

class SolveStage final : public Stage {
 public:
  explicit SolveStage(const StageEnvironment& environment)
      : config_(*environment.config), assets_(*environment.assets),
        resident_(environment.resident), threads_(environment.threads.solve) {}

  std::string name() const override { return "solve"; }
  pb::JobKind kind() const override { return pb::JOB_KIND_SOLVE_POSE; }
  bool heavy(const pb::JobRequest&) const override { return false; }
  StageStatus status() const override { return {true, "Ceres multi-view pose solve"}; }

  void validate(const pb::JobRequest& request) const override {
    const pb::SolvePoseRequest& r = request.solve();
    validate_asset_input(r.asset(), config_);
    validate_view_set(r.views(), config_);
    const int views = static_cast<int>(view_cameras(r.views()).size());
    if (r.correspondences_size() == 0) invalid_argument("correspondences are empty");
    if (r.max_iterations() < 0 || r.max_iterations() > config_.max_steps)
      invalid_argument("max_iterations {} is outside [0, {}]", r.max_iterations(), config_.max_steps);
    for (int i = 0; i < r.correspondences_size(); ++i) {
      const pb::ViewCorrespondences& v = r.correspondences(i);
      if (v.view() < 0 || v.view() >= views)
        invalid_argument("correspondences[{}].view {} is outside [0, {})", i, v.view(), views);
      for (int k = 0; k < v.matches_size(); ++k) {
        const pb::Correspondence& m = v.matches(k);
        if (!std::isfinite(m.u()) || !std::isfinite(m.v()) || !std::isfinite(m.weight()) ||
            m.weight() < 0 || !std::isfinite(m.point().b1()) || !std::isfinite(m.point().b2()))
          invalid_argument("correspondences[{}].matches[{}] has a non-finite or negative value", i, k);
      }
    }
  }

  pb::JobResult run(const pb::JobRequest& request, JobContext& context) override {
    const pb::SolvePoseRequest& r = request.solve();
    const auto shared = resident_->assets.get(r.asset(), assets_, config_.max_asset_bytes);
    const asset::Asset& loaded = *shared;
    const std::vector<render::Camera> cameras = view_cameras(r.views());
    solve::SolveInput input;
    input.asset = &loaded;
    input.framing = render::rest_framing(loaded);
    std::map<int, size_t> view_slot;
    for (const pb::ViewCorrespondences& v : r.correspondences()) {
      auto [it, added] = view_slot.emplace(v.view(), input.views.size());
      if (added) input.views.push_back({cameras[static_cast<size_t>(v.view())], {}});
      auto& out = input.views[it->second].correspondences;
      for (const pb::Correspondence& m : v.matches()) {
        solve::Correspondence c;
        c.point = {m.point().triangle(), m.point().b1(), m.point().b2()};
        c.target = {m.u(), m.v()};
        c.confidence = m.weight() == 0 ? 1.0f : m.weight();
        out.push_back(c);
      }
    }
    solve::SolveOptions options;
    if (r.max_iterations() > 0) options.max_iterations = r.max_iterations();
    options.threads = threads_;
    const solve::SolveResult solved = solve::solve_pose(
        input, options, context.token(), [&](const ProgressEvent& e) { context.progress(e); });

    pb::JobResult result;
    pb::SolvePoseResult* out = result.mutable_solve();
    for (size_t j = 0; j < solved.joint_rotations.size() && j < loaded.skeleton.joints.size(); ++j) {
      pb::JointRotation* rotation = out->add_rotations();
      rotation->set_joint(loaded.skeleton.joints[j].name);
      const Eigen::Quaternionf& q = solved.joint_rotations[j];
      for (float value : {q.x(), q.y(), q.z(), q.w()}) rotation->add_rotation(value);
    }
    out->set_iterations(solved.iterations);
    auto& metrics = *out->mutable_metrics();
    metrics["before_mean_px"] = solved.before.mean_px;
    metrics["after_mean_px"] = solved.after.mean_px;
    metrics["after_median_px"] = solved.after.median_px;
    metrics["after_p90_px"] = solved.after.p90_px;
    metrics["initial_cost"] = solved.initial_cost;
    metrics["final_cost"] = solved.final_cost;
    metrics["time_s"] = solved.time_s;
    metrics["converged"] = solved.converged ? 1.0 : 0.0;
    return result;
  }

 private:
  const ServerConfig& config_;
  const AssetStore& assets_;
  std::shared_ptr<Resident> resident_;
  int threads_;
};

}  // namespace

std::unique_ptr<Stage> make_solve_stage(const StageEnvironment& environment) {
  return std::make_unique<SolveStage>(environment);
}

}  // namespace a3d::server
