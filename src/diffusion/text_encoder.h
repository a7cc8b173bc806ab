// The OpenCLIP text tower as MVDream uses it (docs/diffusion.md, "Text encoder"): token +
// positional embedding, the causal transformer up to the configured layer ("penultimate" skips the
// last), then ln_final. Keys under `cond_stage_model.model.`.
#pragma once

#include <memory>
#include <string>

#include <ATen/ATen.h>

#include "diffusion/config.h"
#include "diffusion/weights.h"

namespace a3d::diffusion {

class TextEncoder {
 public:
  TextEncoder(const TextConfig& config, Weights& weights, const std::string& prefix = "cond_stage_model.model.");
  ~TextEncoder();
  TextEncoder(TextEncoder&&) noexcept;
  TextEncoder& operator=(TextEncoder&&) noexcept;

  // tokens [B, context_length] int64 ids in [0, vocab_size) → [B, context_length, width].
  at::Tensor encode(const at::Tensor& tokens) const;
  const TextConfig& config() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace a3d::diffusion
