// Loads the MVDream model directory once at start-up (the one place the server touches libtorch
// outside the stages that run it).
#include <chrono>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/torch_threads.h"
#include "keypoints/features_torch.h"
#include "server/resident.h"

namespace a3d::server::detail {

void load_mvdream(const ServerConfig& config, const ThreadSettings& threads, Resident& out) {
  ResidentModel& model = out.mvdream_info;
  // libtorch's intra-op pool is process-wide: sized once here, for the heavy slots.
  diffusion::apply_torch_threads(threads);
  diffusion::ModelParts parts;
  // "auto" is f32 on this CPU build: bf16 matmuls are emulated on CPUs without AMX/AVX512-BF16 and
  // are slower than f32 there; a deployment that wants bf16 asks for it.
  model.precision = config.model_precision == "bf16" ? "bf16" : "f32";
  parts.dtype = model.precision == "bf16" ? at::kBFloat16 : at::kFloat;
  const auto start = std::chrono::steady_clock::now();
  try {
    out.mvdream = std::make_shared<const diffusion::MvDreamModel>(
        diffusion::MvDreamModel::load(config.model_dir, parts));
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
    const diffusion::MvDreamModel& m = *out.mvdream;
    keypoints::DiffusionFeatureOptions options;
    options.input_size = static_cast<int>(m.config().unet.image_size * m.vae().downsample_factor());
    out.features = std::make_shared<keypoints::DiffusionFeatureExtractor>(
        m.unet(), m.vae(), m.config().schedule, m.encode_prompts({""}), options);
  } catch (const Error& e) {
    // The model still serves generation; only the "features" correspondence method is missing.
    spdlog::error("diffusion features unavailable: {}", e.what());
  }
}

}  // namespace a3d::server::detail
