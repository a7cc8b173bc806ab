// The Articulate stage: the whole pipeline (src/pipeline) as one job. Target-image mode: the client
// gives one target image per reference view, or names one of the asset's own clips and a time
// whose render becomes the targets (a run with a known answer, reported as MPJPE). Text mode: the
// targets are generated from the prompt(s) by RSActrl on the resident model, through an
// ArticulationCache the stage keeps for the server's life, so further prompts on an asset reuse
// its inversion. The job streams the pipeline's stage changes and per-step progress and ends
// with the posed GLB, the per-joint rotations, the target views, a contact sheet and metrics.
#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "asset/model.h"
#include "asset/pose.h"
#include "core/error.h"
#include "diffusion/model.h"
#include "pipeline/target_mode.h"
#include "pipeline/evaluation.h"
#include "pipeline/text_mode.h"
#include "render/renderer.h"
#include "server/image_codec.h"
#include "server/model_stages.h"
#include "server/stage_convert.h"
#include "server/stage_views.h"

namespace a3d::server {
namespace {

pb::Image png_image(const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, rgb.channels() == 4 ? cv::COLOR_RGBA2BGRA : cv::COLOR_RGB2BGR);
  std::vector<uint8_t> bytes;
  if (!cv::imencode(".png", bgr, bytes)) internal_error("articulate: PNG encoding failed");
  pb::Image image;
  image.set_width(rgb.cols);
  image.set_height(rgb.rows);
  image.set_channels(rgb.channels());
  image.set_format(pb::Image::FORMAT_PNG);
  image.set_data(bytes.data(), bytes.size());
  return image;
}

class ArticulateStage final : public Stage {
 public:
  explicit ArticulateStage(const StageEnvironment& environment)
      : config_(*environment.config), assets_(*environment.assets),
        resident_(environment.resident), solve_threads_(environment.threads.solve) {
    models_.features = resident_->features;
  }

  std::string name() const override { return "articulate"; }
  pb::JobKind kind() const override { return pb::JOB_KIND_ARTICULATE; }
  bool heavy(const pb::JobRequest&) const override { return true; }
  StageStatus status() const override {
    if (!resident_->renderer) return {false, "needs the renderer: " + resident_->renderer_detail};
    return {true, "target-image and clip modes; text mode: " + text_mode_status()};
  }

  void validate(const pb::JobRequest& request) const override {
    const pb::ArticulateRequest& r = request.articulate();
    validate_asset_input(r.asset(), config_);
    validate_view_set(r.views(), config_);
    if (r.views().cameras_size() > 0)
      invalid_argument("articulate poses through the reference view set; views.cameras is not "
                       "supported (set views.views and views.size)");
    validate_prompt(r.prompt(), "prompt", config_, false);
    validate_prompt(r.source_prompt(), "source_prompt", config_, false);
    validate_prompt_list(r.more_prompts(), "more_prompts", config_);
    if (!std::isfinite(r.target_time()) || r.target_time() < 0)
      invalid_argument("target_time {} must be finite and >= 0", r.target_time());
    const pipeline::ArticulateOptions o = options(r);
    if (r.target_images_size() > 0 && !r.target_clip().empty())
      invalid_argument("give target_images or target_clip, not both");
    if (r.target_images_size() > 0) {
      if (r.target_images_size() != o.views)
        invalid_argument("{} target_images for {} views; give one per view", r.target_images_size(), o.views);
      decode_targets(r.target_images(), nullptr, o.image_size, "target_images");
    }
    const bool text_mode = r.target_images_size() == 0 && r.target_clip().empty();
    if (!text_mode && r.more_prompts_size() > 0)
      invalid_argument("more_prompts are for text mode (no target_images, no target_clip)");
    if (text_mode) validate_text_mode(r);
    keypoints::choose_method(o.keypoints, models_);
  }

  pb::JobResult run(const pb::JobRequest& request, JobContext& context) override {
    const pb::ArticulateRequest& r = request.articulate();
    const auto loaded = resident_->assets.get(r.asset(), assets_, config_.max_asset_bytes);
    pipeline::ArticulateOptions o = options(r);
    o.keypoints.asset_is_quadruped = keypoints::is_quadruped(*loaded);
    render::Renderer& renderer = *resident_->renderer;
    if (r.target_images_size() == 0 && r.target_clip().empty()) return run_text_mode(r, *loaded, o, context);
    const std::vector<keypoints::TargetView> targets =
        r.target_images_size() > 0
            ? decode_targets(r.target_images(), nullptr, o.image_size, "target_images")
            : pipeline::render_clip_targets(renderer, *loaded, r.target_clip(), r.target_time(), o);
    const pipeline::ArticulateResult posed = pipeline::articulate_to_targets(
        renderer, *loaded, targets, o, models_, context.token(),
        [&](const ProgressEvent& e) { context.progress(e); });

    pb::JobResult result;
    pb::ArticulateResult* out = result.mutable_articulate();
    fill(posed, *loaded, out);
    auto& metrics = *out->mutable_metrics();
    metrics["inversion_reused"] = 0;  // target-image mode runs no inversion
    if (!r.target_clip().empty()) {
      // The clip's pose is the known answer: how close the solve came, against how far rest was,
      // against the raw frame, the frame without its bone translations and the representable pose
      // nearest it (pipeline/evaluation.h).
      const pipeline::ClipErrors e = pipeline::clip_errors(
          *loaded, posed.pose,
          pipeline::clip_references(*loaded, pipeline::clip_pose(*loaded, r.target_clip(), r.target_time())));
      metrics["mpjpe_percent"] = e.raw.mpjpe_percent;
      metrics["vertex_error_percent"] = e.raw.vertex_percent;
      metrics["rest_mpjpe_percent"] = e.rest_raw.mpjpe_percent;
      metrics["representable_mpjpe_percent"] = e.representable.mpjpe_percent;
      metrics["representable_vertex_error_percent"] = e.representable.vertex_percent;
      metrics["rest_representable_mpjpe_percent"] = e.rest_representable.mpjpe_percent;
      metrics["nearest_mpjpe_percent"] = e.nearest.mpjpe_percent;
      metrics["nearest_vertex_error_percent"] = e.nearest.vertex_percent;
      metrics["rest_nearest_mpjpe_percent"] = e.rest_nearest.mpjpe_percent;
      metrics["nearest_floor_mpjpe_percent"] = e.floor.mpjpe_percent;
    }
    spdlog::info("job={} articulated with {} pairs: {:.2f} px → {:.2f} px", context.job_id(),
                 posed.correspondences.total_pairs(), posed.solve.before.mean_px,
                 posed.solve.after.mean_px);
    return result;
  }

 private:
  // The parts of a result both modes share.
  static void fill(const pipeline::ArticulateResult& posed, const asset::Asset& loaded,
                   pb::ArticulateResult* out) {
    out->set_posed_glb(posed.glb.data(), posed.glb.size());
    for (const auto& joint : loaded.skeleton.joints) {
      auto it = posed.joint_rotations.find(joint.name);
      if (it == posed.joint_rotations.end()) continue;
      pb::JointRotation* rotation = out->add_rotations();
      rotation->set_joint(joint.name);
      for (float value : {it->second.x(), it->second.y(), it->second.z(), it->second.w()})
        rotation->add_rotation(value);
    }
    for (const cv::Mat& target : posed.targets) *out->add_target_views() = to_image(target, pb::Image::FORMAT_U8);
    if (!posed.contact_sheet.empty()) *out->mutable_contact_sheet() = png_image(posed.contact_sheet);
    out->set_keypoint_method(std::string(keypoints::to_string(posed.correspondences.method)));
    out->set_keypoint_reason(posed.correspondences.reason);
    auto& metrics = *out->mutable_metrics();
    metrics["pairs"] = static_cast<double>(posed.correspondences.total_pairs());
    metrics["before_mean_px"] = posed.solve.before.mean_px;
    metrics["after_mean_px"] = posed.solve.after.mean_px;
    metrics["after_median_px"] = posed.solve.after.median_px;
    metrics["solve_iterations"] = posed.solve.iterations;
    metrics["total_s"] = posed.total_seconds();
    metrics["refine_rounds"] = posed.rounds.empty() ? 0.0 : static_cast<double>(posed.rounds.size() - 1);
    metrics["refine_chosen_round"] = posed.chosen_round;
    for (const pipeline::StageTiming& t : posed.timings) metrics[t.stage + "_s"] = t.seconds;
  }

  std::string text_mode_status() const {
    if (!resident_->mvdream) return "not serving (" + resident_->mvdream_info.detail + ")";
    return "serving on the resident model, inversions cached per asset";
  }

  int model_size() const {
    const diffusion::MvDreamModel& m = *resident_->mvdream;
    return static_cast<int>(m.config().unet.image_size * m.vae().downsample_factor());
  }

  void validate_text_mode(const pb::ArticulateRequest& r) const {
    if (!resident_->mvdream)
      fail(ErrorCode::kUnavailable, "articulate text mode needs the diffusion model: {}",
           resident_->mvdream_info.detail);
    validate_prompt(r.prompt(), "prompt", config_, true);
    if (r.views().size() != 0 && r.views().size() != model_size())
      invalid_argument("views.size {} does not match the model's {} px views (give 0 or {})",
                       r.views().size(), model_size(), model_size());
    if (r.steps() < 0 || r.steps() > config_.max_steps)
      invalid_argument("steps {} is outside [0, {}]", r.steps(), config_.max_steps);
    if (!std::isfinite(r.guidance_scale()) || r.guidance_scale() < 0)
      invalid_argument("guidance_scale {} must be finite and >= 0", r.guidance_scale());
    text_options(r).rsactrl.validate(options(r).views);
  }

  static pipeline::TextModeOptions text_options(const pb::ArticulateRequest& r) {
    pipeline::TextModeOptions t;
    t.source_prompt = r.source_prompt();
    t.rsactrl = rsactrl_options(r.steps(), r.guidance_scale());
    return t;
  }

  static void text_metrics(const pipeline::TextModeMetrics& m, pb::ArticulateResult* out) {
    out->set_prompt(m.target_prompt);
    auto& metrics = *out->mutable_metrics();
    metrics["inversion_reused"] = m.inversion_ran ? 0 : 1;
    metrics["cache_hit"] = m.cache_hit ? 1 : 0;
    metrics["depth"] = m.depth;
    metrics["unet_calls"] = static_cast<double>(m.unet_calls);
    metrics["unet_images"] = static_cast<double>(m.unet_images);
  }

  pb::JobResult run_text_mode(const pb::ArticulateRequest& r, const asset::Asset& loaded,
                              pipeline::ArticulateOptions o, JobContext& context) {
    o.image_size = model_size();
    const pipeline::TextModeOptions t = text_options(r);
    render::Renderer& renderer = *resident_->renderer;
    const diffusion::MvDreamModel& model = *resident_->mvdream;
    const ProgressFn progress = [&](const ProgressEvent& e) { context.progress(e); };
    pb::JobResult result;
    pb::ArticulateResult* out = result.mutable_articulate();
    if (r.more_prompts_size() == 0) {
      const pipeline::TextArticulateResult posed = pipeline::articulate_prompt(
          renderer, model, loaded, r.prompt(), o, t, &cache_, models_, context.token(), progress);
      fill(posed.job, loaded, out);
      text_metrics(posed.text, out);
    } else {
      std::vector<std::string> prompts{r.prompt()};
      prompts.insert(prompts.end(), r.more_prompts().begin(), r.more_prompts().end());
      const pipeline::MultiPromptResult posed = pipeline::articulate_prompts(
          renderer, model, loaded, prompts, o, t, &cache_, models_, context.token(), progress);
      for (size_t i = 0; i < posed.prompts.size(); ++i) {
        pb::ArticulateResult* one = i == 0 ? out : out->add_more();
        fill(posed.prompts[i].job, loaded, one);
        text_metrics(posed.prompts[i].text, one);
      }
      out->set_animated_glb(posed.glb.data(), posed.glb.size());
    }
    const pipeline::ArticulationCacheStats stats = cache_.stats();
    spdlog::info("job={} text mode: {} prompt(s), inversion {}; cache {} entries, {} hits / {} misses",
                 context.job_id(), 1 + r.more_prompts_size(),
                 out->metrics().at("inversion_reused") > 0 ? "reused" : "computed", stats.entries,
                 stats.hits, stats.misses);
    return result;
  }

  pipeline::ArticulationCache cache_;

  pipeline::ArticulateOptions options(const pb::ArticulateRequest& r) const {
    pipeline::ArticulateOptions o;
    if (r.views().views() > 0) o.views = r.views().views();
    if (r.views().size() > 0) o.image_size = r.views().size();
    o.max_views = config_.max_views;
    o.keypoints.method = keypoints::parse_method(r.keypoint_method().empty() ? "auto" : r.keypoint_method());
    o.solve.threads = solve_threads_;
    return o;
  }

  const ServerConfig& config_;
  const AssetStore& assets_;
  std::shared_ptr<Resident> resident_;
  int solve_threads_;
  keypoints::KeypointModels models_;
};

}  // namespace

std::unique_ptr<Stage> make_articulate_stage(const StageEnvironment& environment) {
  return std::make_unique<ArticulateStage>(environment);
}

}  // namespace a3d::server
