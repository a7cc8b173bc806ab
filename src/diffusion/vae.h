// AutoencoderKL (docs/diffusion.md, "VAE"): the encoder to a diagonal Gaussian posterior and the
// decoder, under the reference's `first_stage_model.` keys, for any VaeConfig.
#pragma once

#include <memory>
#include <string>

#include <ATen/ATen.h>

#include "diffusion/config.h"
#include "diffusion/weights.h"

namespace a3d::diffusion {

struct VaePosterior {
  at::Tensor moments;  // [N, 2·embed_dim, h, w] (quant_conv output)
  at::Tensor mean;     // [N, embed_dim, h, w]
  at::Tensor logvar;   // clamped to [−30, 20]
  at::Tensor std;      // exp(logvar / 2)
};

class AutoencoderKL {
 public:
  // `with_encoder = false` skips the encoder and quant_conv (decode-only use).
  AutoencoderKL(const VaeConfig& config, Weights& weights, bool with_encoder = true,
                const std::string& prefix = "first_stage_model.");
  ~AutoencoderKL();
  AutoencoderKL(AutoencoderKL&&) noexcept;
  AutoencoderKL& operator=(AutoencoderKL&&) noexcept;

  // image [N, in_channels, H, W] in [−1, 1], H and W divisible by 2^(levels−1).
  // Images run in groups of `images_per_pass` (0: as many as keep the largest activation near
  // 64 MiB, which is fastest here); results do not depend on the grouping.
  VaePosterior encode(const at::Tensor& image, int64_t images_per_pass = 0) const;
  // z [N, embed_dim, h, w] in VAE space (already divided by the scale factor) → image, unclamped.
  at::Tensor decode(const at::Tensor& z, int64_t images_per_pass = 0) const;
  // 2^(levels−1): image pixels per latent pixel.
  int64_t downsample_factor() const;
  bool has_encoder() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace a3d::diffusion
