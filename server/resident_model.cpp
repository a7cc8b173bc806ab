// Loads the MVDream model directory once at start-up (the one place the server touches libtorch
// outside the stages that run it).
#include <chrono>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/torch_threads.h"
#include "pipeline/text_mode.h"
#include "server/resident.h"

namespace a3d::server::detail {

void load_mvdream(const ServerConfig& config, const ThreadSettings& threads, Resident& out) {
  ResidentModel& model = out.mvdream_info;
  // libtorch's intra-op pool is process-wide: sized once here, for the heavy slots.
  diffusion::apply_torch_threads(threads);
  diffusion::ModelParts parts;
  // "auto" resolves per the processor (bf16 where it has native bf16 dot products: measured 1.3x
  // faster than f32 for the UNet on a Zen 4 without AMX, benchmarks/diffusion/REPORT.md).
  parts.precision = diffusion::parse_precision(config.model_precision);
  model.precision = config.model_precision;  // until the load resolves it
  const auto start = std::chrono::steady_clock::now();
  try {
    out.mvdream = std::make_shared<const diffusion::MvDreamModel>(
        diffusion::MvDreamModel::load(config.model_dir, parts));
    model.precision = diffusion::to_string(out.mvdream->precision());
    const auto& unet = out.mvdream->config().unet;
    model.loaded = true;
    model.detail = fmt::format(
        "MVDream from {}: {} px views, UNet {} channels, {} ({:.1f} s to load)", config.model_dir,
        unet.image_size * out.mvdream->vae().downsample_factor(), unet.model_channels, model.precision,
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    spdlog::info("model mvdream loaded: {} (precision {} from config '{}')", model.detail,
                 model.precision, config.model_precision);
  } catch (const Error& e) {
    model.detail = fmt::format("model directory '{}' failed to load: {}", config.model_dir, e.what());
    spdlog::error("{}", model.detail);
    return;
  }
  try {
    // The keypoint stage's "features" method borrows the same UNet and VAE (no second network).
    // The same extractor the pipeline's text mode builds, so both stages match alike.
    out.features = pipeline::resident_feature_extractor(*out.mvdream);
  } catch (const Error& e) {
    // The model still serves generation; only the "features" correspondence method is missing.
    spdlog::error("diffusion features unavailable: {}", e.what());
  }
}

}  // namespace a3d::server::detail
