// The Generate stage: RSActrl posed target views (src/diffusion) on the resident MVDream model. The
// asset's rest pose is rendered through the request's views (the resident renderer, grey
// background, docs/rsactrl.md "Background and outputs"), inverted with the source prompt and
// re-denoised with the target prompt. Every DDIM step is one progress event (phase inversion /
// articulation, step/total, elapsed, ETA); previews ride on the step's event; a cancel stops it
// within one UNet call.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "asset/model.h"
#include "asset/pose.h"
#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/rsactrl.h"
#include "render/renderer.h"
#include "server/image_codec.h"
#include "server/model_stages.h"
#include "server/stage_convert.h"
#include "server/stage_views.h"

namespace a3d::server {
namespace {

// Uniform grey (docs/rsactrl.md, "Background and outputs").
constexpr float kBackground = 0.5f;
constexpr const char* kPromptSuffix = ", 3d asset";
constexpr int kPreviewSide = 64;             // previews are at most this many pixels per view

// [V, 3, H, W] in [−1, 1] → one RGB8 Image per view.
std::vector<pb::Image> to_images(const at::Tensor& images) {
  const at::Tensor u8 = diffusion::to_uint8_nhwc(images).contiguous();
  std::vector<pb::Image> out;
  for (int64_t v = 0; v < u8.size(0); ++v) {
    const at::Tensor view = u8[v].contiguous();
    const cv::Mat rgb(static_cast<int>(view.size(0)), static_cast<int>(view.size(1)), CV_8UC3,
                      view.data_ptr<uint8_t>());
    out.push_back(to_image(rgb, pb::Image::FORMAT_U8));
  }
  return out;
}

// All views side by side, each shrunk to at most kPreviewSide pixels: one small RGB8 image.
pb::Image preview_strip(const at::Tensor& images) {
  const at::Tensor u8 = diffusion::to_uint8_nhwc(images).contiguous();
  std::vector<cv::Mat> tiles;
  for (int64_t v = 0; v < u8.size(0); ++v) {
    const at::Tensor view = u8[v].contiguous();
    const cv::Mat rgb(static_cast<int>(view.size(0)), static_cast<int>(view.size(1)), CV_8UC3,
                      view.data_ptr<uint8_t>());
    const int side = std::min(kPreviewSide, rgb.cols);
    cv::Mat small;
    cv::resize(rgb, small, {side, side}, 0, 0, cv::INTER_AREA);
    tiles.push_back(small);
  }
  cv::Mat strip;
  cv::hconcat(tiles, strip);
  return to_image(strip, pb::Image::FORMAT_U8);
}

std::string default_source_prompt(const std::string& filename) {
  const std::string stem = std::filesystem::path(filename).stem().string();
  return stem.empty() ? "an object" : "a " + stem;
}

class GenerateStage final : public Stage {
 public:
  explicit GenerateStage(const StageEnvironment& environment)
      : config_(*environment.config), assets_(*environment.assets),
        resident_(environment.resident) {}

  std::string name() const override { return "generate"; }
  pb::JobKind kind() const override { return pb::JOB_KIND_GENERATE; }
  bool heavy(const pb::JobRequest&) const override { return true; }
  StageStatus status() const override {
    if (!resident_->mvdream) return {false, resident_->mvdream_info.detail};
    if (!resident_->renderer) return {false, "needs the renderer: " + resident_->renderer_detail};
    return {true, resident_->mvdream_info.detail};
  }

  void validate(const pb::JobRequest& request) const override {
    const pb::GenerateRequest& r = request.generate();
    validate_asset_input(r.asset(), config_);
    validate_view_set(r.views(), config_);
    validate_prompt(r.target_prompt(), "target_prompt", config_, true);
    validate_prompt(r.source_prompt(), "source_prompt", config_, false);
    const int size = model_size();
    if (r.views().size() != 0 && r.views().size() != size)
      invalid_argument("views.size {} does not match the model's {} px views (give 0 or {})",
                       r.views().size(), size, size);
    if (r.steps() < 0 || r.steps() > config_.max_steps)
      invalid_argument("steps {} is outside [0, {}]", r.steps(), config_.max_steps);
    if (!std::isfinite(r.guidance_scale()) || r.guidance_scale() < 0)
      invalid_argument("guidance_scale {} must be finite and >= 0", r.guidance_scale());
    if (r.preview_every() < 0) invalid_argument("preview_every {} is negative", r.preview_every());
    options(r).validate(static_cast<int>(cameras(r).size()));
  }

  pb::JobResult run(const pb::JobRequest& request, JobContext& context) override {
    const pb::GenerateRequest& r = request.generate();
    c10::InferenceMode inference;
    StageClock clock("generate");
    const diffusion::MvDreamModel& model = *resident_->mvdream;
    const auto loaded = resident_->assets.get(r.asset(), assets_, config_.max_asset_bytes);
    const std::vector<render::Camera> views = cameras(r);
    render::RenderOptions render_options;
    render_options.background = {kBackground, kBackground, kBackground, 1.0f};
    render_options.buffers = render::kColor;
    const std::vector<render::ViewImages> renders = resident_->renderer->render(
        *loaded, asset::rest_pose(loaded->tree), render::rest_framing(*loaded), views, render_options);

    diffusion::RsactrlInputs inputs;
    std::vector<at::Tensor> images, rows;
    for (size_t v = 0; v < views.size(); ++v) {
      cv::Mat rgb;
      cv::cvtColor(renders[v].color, rgb, cv::COLOR_RGBA2RGB);
      cv::Mat f;
      rgb.convertTo(f, CV_32FC3, 2.0 / 255.0, -1.0);
      images.push_back(at::from_blob(f.data, {f.rows, f.cols, 3}, at::kFloat).permute({2, 0, 1}).clone(at::MemoryFormat::Contiguous));
      rows.push_back(at::tensor(std::vector<float>(views[v].conditioning.begin(), views[v].conditioning.end())));
    }
    inputs.images = at::stack(images);
    inputs.cameras = at::stack(rows);
    const std::string source = r.source_prompt().empty()
                                   ? default_source_prompt(r.asset().filename())
                                   : r.source_prompt();
    const at::Tensor contexts =
        model.encode_prompts({source + kPromptSuffix, r.target_prompt() + kPromptSuffix, ""});
    inputs.source_context = contexts.narrow(0, 0, 1);
    inputs.target_context = contexts.narrow(0, 1, 1);
    inputs.negative_context = contexts.narrow(0, 2, 1);
    context.progress(clock.event(0, 0, "prepare",
                                 fmt::format("{} views, '{}' → '{}'", views.size(), source,
                                             r.target_prompt())));

    // A preview arrives just before its step's progress and rides on that step's event.
    std::optional<pb::Image> pending_preview;
    diffusion::RsactrlCallbacks callbacks;
    callbacks.cancel = context.token();
    callbacks.progress = [&](const ProgressEvent& e) {
      context.progress(e, pending_preview ? &*pending_preview : nullptr);
      pending_preview.reset();
    };
    callbacks.preview = [&](const diffusion::Preview& p) { pending_preview = preview_strip(p.images); };
    const diffusion::RsactrlOptions rsactrl_options = options(r);
    const diffusion::RsactrlResult generated =
        diffusion::generate(diffusion::rsactrl_model(model), inputs, rsactrl_options, callbacks);

    pb::JobResult result;
    pb::GenerateResult* out = result.mutable_generate();
    for (pb::Image& image : to_images(generated.targets)) *out->add_target_views() = std::move(image);
    for (pb::Image& image : to_images(generated.sources)) *out->add_source_views() = std::move(image);
    const diffusion::RsactrlDiagnostics& d = generated.diagnostics;
    auto& metrics = *out->mutable_metrics();
    metrics["steps"] = rsactrl_options.steps;
    metrics["depth"] = d.depth;
    metrics["unet_calls"] = static_cast<double>(d.unet_calls);
    metrics["unet_images"] = static_cast<double>(d.unet_images);
    metrics["encode_s"] = d.encode_s;
    metrics["inversion_s"] = d.inversion_s;
    metrics["articulation_s"] = d.articulation_s;
    metrics["decode_s"] = d.decode_s;
    spdlog::info("job={} generated {} views at depth {} ({} UNet calls)", context.job_id(),
                 views.size(), d.depth, d.unet_calls);
    return result;
  }

 private:
  int model_size() const {
    if (!resident_->mvdream) return 0;
    const diffusion::MvDreamModel& m = *resident_->mvdream;
    return static_cast<int>(m.config().unet.image_size * m.vae().downsample_factor());
  }

  std::vector<render::Camera> cameras(const pb::GenerateRequest& r) const {
    pb::ViewSet views = r.views();
    views.set_size(model_size());
    return view_cameras(views);
  }

  static diffusion::RsactrlOptions options(const pb::GenerateRequest& r) {
    diffusion::RsactrlOptions o = rsactrl_options(r.steps(), r.guidance_scale());
    o.preview_every = r.preview_every();
    return o;
  }

  const ServerConfig& config_;
  const AssetStore& assets_;
  std::shared_ptr<Resident> resident_;
};

}  // namespace

std::unique_ptr<Stage> make_generate_stage(const StageEnvironment& environment) {
  return std::make_unique<GenerateStage>(environment);
}

}  // namespace a3d::server
