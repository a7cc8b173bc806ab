// A model directory (docs/models.md, "The model directory") loaded as one object: model.json,
// weights.safetensors under the checkpoint's key names, and the BPE vocabulary. Components can be
// left out to save memory.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "diffusion/config.h"
#include "diffusion/ddim.h"
#include "diffusion/precision.h"
#include "diffusion/text_encoder.h"
#include "diffusion/tokenizer.h"
#include "diffusion/unet.h"
#include "diffusion/vae.h"

namespace a3d::diffusion {

struct ModelParts {
  bool unet = true;
  bool vae_encoder = true;
  bool vae_decoder = true;
  bool text = true;
  bool tokenizer = true;  // needs bpe_simple_vocab_16e6.txt.gz in the directory
  // Resolved once at load (auto per the CPU, see precision.h); weights are converted to it then.
  Precision precision = Precision::kF32;
};

class MvDreamModel {
 public:
  static constexpr const char* kConfigFile = "model.json";
  static constexpr const char* kWeightsFile = "weights.safetensors";
  static constexpr const char* kVocabFile = "bpe_simple_vocab_16e6.txt.gz";

  // Errors name the file and the missing, mis-shaped or unexpected key.
  static MvDreamModel load(const std::string& dir, const ModelParts& parts = {});
  // Seeded random weights in memory (benchmarks); no tokenizer.
  static MvDreamModel random(const ModelConfig& config, uint64_t seed, ModelParts parts = {});

  const ModelConfig& config() const { return config_; }
  const NoiseSchedule& schedule() const { return schedule_; }
  // The resolved compute precision (never kAuto). Every module returns f32 tensors whatever it is.
  Precision precision() const { return precision_; }
  // Each throws kFailedPrecondition when the part was not loaded.
  const MultiViewUNet& unet() const;
  MultiViewUNet& unet();
  const AutoencoderKL& vae() const;
  const TextEncoder& text() const;
  const Tokenizer& tokenizer() const;

  // tokenize + text tower: [B, 77, context_dim].
  at::Tensor encode_prompts(const std::vector<std::string>& prompts) const;
  // image in [−1, 1] → scale_factor · posterior mean (the deterministic latent used for inversion).
  at::Tensor encode_latents(const at::Tensor& image) const;
  // diffusion-space latent → image (unclamped, about [−1, 1]).
  at::Tensor decode_latents(const at::Tensor& z) const;

 private:
  ModelConfig config_;
  NoiseSchedule schedule_;
  Precision precision_ = Precision::kF32;
  std::shared_ptr<MultiViewUNet> unet_;
  std::shared_ptr<AutoencoderKL> vae_;
  std::shared_ptr<TextEncoder> text_;
  std::shared_ptr<Tokenizer> tokenizer_;
};

// init-weights: writes model.json, weights.safetensors (every key of the reference checkpoint for
// this config, including the skipped text layer, text_projection, logit_scale and the 12 schedule
// buffers) and, when `vocab_path` is non-empty, a copy of the vocabulary. Returns the key count.
size_t write_random_model(const ModelConfig& config, uint64_t seed, const std::string& dir,
                          const std::string& vocab_path);

// Image in [−1, 1] → uint8 NHWC by truncation of 255·clamp((x+1)/2, 0, 1), as the reference scripts.
at::Tensor to_uint8_nhwc(const at::Tensor& image);

}  // namespace a3d::diffusion
