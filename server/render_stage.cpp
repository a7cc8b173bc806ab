// The Render stage: the resident Vulkan renderer (src/render) behind the Stage interface. All views
// go through one renderer call (one submission: the renderer batches views into one atlas), then
// each view is streamed in order; a cancel lands before the render and between the streamed views.
// View images are persisted once, in the result; the durable event log keeps the views' headers.
#include <spdlog/spdlog.h>

#include "asset/model.h"
#include "asset/pose.h"
#include "core/error.h"
#include "render/camera.h"
#include "render/renderer.h"
#include "server/image_codec.h"
#include "server/render_stage.h"
#include "server/stage_views.h"

namespace a3d::server {
namespace {

void set_matrix(pb::Matrix4* out, const Eigen::Matrix4f& m) {
  out->clear_m();
  for (int i = 0; i < 16; ++i) out->add_m(m.data()[i]);  // Eigen is column-major, like glTF
}

class RenderStage final : public Stage {
 public:
  explicit RenderStage(const StageEnvironment& environment)
      : config_(*environment.config), assets_(*environment.assets),
        resident_(environment.resident) {}

  std::string name() const override { return "render"; }
  pb::JobKind kind() const override { return pb::JOB_KIND_RENDER; }
  bool heavy(const pb::JobRequest&) const override { return false; }
  StageStatus status() const override {
    return {resident_->renderer != nullptr, resident_->renderer_detail};
  }

  void validate(const pb::JobRequest& request) const override {
    const pb::RenderRequest& r = request.render();
    validate_asset_input(r.asset(), config_);
    validate_view_set(r.views(), config_);
  }

  pb::JobResult run(const pb::JobRequest& request, JobContext& context) override {
    const pb::RenderRequest& r = request.render();
    StageClock clock("render");
    const auto loaded = resident_->assets.get(r.asset(), assets_, config_.max_asset_bytes);
    const std::string name = r.asset().filename().empty() ? "asset.glb" : r.asset().filename();
    const asset::Pose pose = asset::rest_pose(loaded->tree);
    const render::Framing framing = render::rest_framing(*loaded);
    const std::vector<render::Camera> cameras = view_cameras(r.views());
    const int total = static_cast<int>(cameras.size());
    context.progress(clock.event(0, total, "load",
                                 fmt::format("{}: {} vertices, {} joints", name,
                                             loaded->mesh.vertex_count(),
                                             loaded->skeleton.joints.size())));
    render::RenderOptions options;
    options.buffers = render::kColor | (r.depth() ? render::kDepth : 0u) |
                      (r.surface() ? render::kSurface : 0u);
    context.token().throw_if_cancelled("render");
    const std::vector<render::ViewImages> images =
        resident_->renderer->render(*loaded, pose, framing, cameras, options);
    pb::JobResult result;
    pb::RenderResult* out = result.mutable_render();
    for (int v = 0; v < total; ++v) {
      context.token().throw_if_cancelled("render");
      pb::RenderedView* view = out->add_views();
      *view = to_view(v, cameras[static_cast<size_t>(v)], images.at(static_cast<size_t>(v)), r);
      pb::JobEvent event;
      *event.mutable_view() = *view;
      context.emit_result_part(std::move(event));
      context.progress(clock.event(v + 1, total, "view"));
    }
    return result;
  }

 private:
  static pb::RenderedView to_view(int index, const render::Camera& camera,
                                  const render::ViewImages& images, const pb::RenderRequest& r) {
    pb::RenderedView view;
    view.set_index(index);
    set_matrix(view.mutable_world_to_camera(), camera.world_to_camera);
    set_matrix(view.mutable_projection(), camera.projection());
    *view.mutable_color() = to_image(images.color, pb::Image::FORMAT_U8);
    *view.mutable_mask() = to_image(images.mask, pb::Image::FORMAT_U8);
    if (r.depth()) *view.mutable_depth() = to_image(images.depth, pb::Image::FORMAT_F32);
    if (r.surface()) {
      // CV_32SC1 with −1 on background has the same bits as U32 0xFFFFFFFF.
      *view.mutable_triangle_id() = to_image(images.triangle, pb::Image::FORMAT_U32);
      *view.mutable_barycentrics() = to_image(images.barycentric, pb::Image::FORMAT_F32);
    }
    return view;
  }

  const ServerConfig& config_;
  const AssetStore& assets_;
  std::shared_ptr<Resident> resident_;
};

}  // namespace

std::unique_ptr<Stage> make_render_stage(const StageEnvironment& environment) {
  return std::make_unique<RenderStage>(environment);
}

}  // namespace a3d::server
