// The DetectKeypoints stage: rest-pose source renders of the request's asset through its views
// (the resident renderer), the client's target images of the same cameras, and
// keypoints::find_correspondences (src/keypoints) choosing the method; each view's matches are
// streamed, the result carries them ready for SolvePose with the method and why it was chosen.
#include <spdlog/spdlog.h>

#include "asset/model.h"
#include "asset/pose.h"
#include "core/error.h"
#include "keypoints/find_correspondences.h"
#include "render/renderer.h"
#include "server/model_stages.h"
#include "server/stage_convert.h"
#include "server/stage_views.h"

namespace a3d::server {
namespace {

class KeypointsStage final : public Stage {
 public:
  explicit KeypointsStage(const StageEnvironment& environment)
      : config_(*environment.config), assets_(*environment.assets),
        resident_(environment.resident) {
    models_.features = resident_->features;
  }

  std::string name() const override { return "keypoints"; }
  pb::JobKind kind() const override { return pb::JOB_KIND_DETECT_KEYPOINTS; }
  bool heavy(const pb::JobRequest&) const override { return false; }
  StageStatus status() const override {
    if (!resident_->renderer)
      return {false, "needs the renderer for the source views: " + resident_->renderer_detail};
    return {true, fmt::format("methods: classical{}; superanimal not loaded",
                              models_.features ? ", features (MVDream UNet)" : "")};
  }

  void validate(const pb::JobRequest& request) const override {
    const pb::DetectKeypointsRequest& r = request.keypoints();
    validate_asset_input(r.asset(), config_);
    validate_view_set(r.views(), config_);
    const std::vector<render::Camera> cameras = view_cameras(r.views());
    if (r.images_size() != static_cast<int>(cameras.size()))
      invalid_argument("{} target images for {} views; give one image per view", r.images_size(),
                       cameras.size());
    decode_targets(r.images(), &r.masks(), cameras.front().width, "images");
    const keypoints::CorrespondenceRequest correspondence = correspondence_request(r);
    keypoints::choose_method(correspondence, models_);  // an unloaded explicit method is refused now
  }

  pb::JobResult run(const pb::JobRequest& request, JobContext& context) override {
    const pb::DetectKeypointsRequest& r = request.keypoints();
    StageClock clock("keypoints");
    const auto loaded = resident_->assets.get(r.asset(), assets_, config_.max_asset_bytes);
    const std::vector<render::Camera> cameras = view_cameras(r.views());
    const int total = static_cast<int>(cameras.size());
    const std::vector<keypoints::TargetView> targets =
        decode_targets(r.images(), &r.masks(), cameras.front().width, "images");
    const asset::Pose rest = asset::rest_pose(loaded->tree);
    const render::Framing framing = render::rest_framing(*loaded);
    context.token().throw_if_cancelled("keypoints");
    const std::vector<render::ViewImages> renders =
        resident_->renderer->render(*loaded, rest, framing, cameras);
    context.progress(clock.event(0, total, "render", fmt::format("{} source views", total)));

    const keypoints::SourceGeometry geometry = keypoints::source_geometry(*loaded, rest, framing);
    keypoints::CorrespondenceRequest correspondence = correspondence_request(r);
    correspondence.asset_is_quadruped = keypoints::is_quadruped(*loaded, r.category());
    context.token().throw_if_cancelled("keypoints");
    const keypoints::CorrespondenceResult found = keypoints::find_correspondences(
        keypoints::source_views(renders, cameras), targets, geometry, correspondence, models_);
    spdlog::info("job={} keypoints: {} ({}), {} pairs over {} views", context.job_id(),
                 keypoints::to_string(found.method), found.reason, found.total_pairs(), total);

    pb::JobResult result;
    pb::DetectKeypointsResult* out = result.mutable_keypoints();
    out->set_method(std::string(keypoints::to_string(found.method)));
    out->set_reason(found.reason);
    for (const keypoints::ViewCorrespondences& view : found.views) {
      context.token().throw_if_cancelled("keypoints");
      *out->add_correspondences() = to_proto(view);
      pb::JobEvent event;
      *event.mutable_keypoints() = to_view_keypoints(view);
      *out->add_views() = event.keypoints();
      context.emit(std::move(event));
      ProgressEvent step = clock.event(view.view + 1, total, "view");
      step.metrics["pairs"] = static_cast<double>(view.pairs.size());
      step.message = found.reason;
      context.progress(step);
    }
    return result;
  }

 private:
  static keypoints::CorrespondenceRequest correspondence_request(const pb::DetectKeypointsRequest& r) {
    keypoints::CorrespondenceRequest request;
    request.method = keypoints::parse_method(r.method().empty() ? "auto" : r.method());
    request.category = r.category();
    return request;
  }

  const ServerConfig& config_;
  const AssetStore& assets_;
  std::shared_ptr<Resident> resident_;
  keypoints::KeypointModels models_;
};

}  // namespace

std::unique_ptr<Stage> make_keypoints_stage(const StageEnvironment& environment) {
  return std::make_unique<KeypointsStage>(environment);
}

}  // namespace a3d::server
