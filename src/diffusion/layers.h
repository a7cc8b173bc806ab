// The small building blocks shared by the UNet, the VAE and the text tower, each holding its
// weights (taken from a Weights store by checkpoint key) and computing in the weights' dtype.
#pragma once

#include <cstdint>
#include <string>

#include <ATen/ATen.h>

#include "diffusion/weights.h"

namespace a3d::diffusion {

// Rows [n, c] (row-major) as the channels-last image [1, c, 1, n], a view for contiguous rows: a
// product with a weight matrix then runs as oneDNN's 1×1 convolution, which on this CPU reaches
// about twice what Debian's OpenBLAS does for f32 (benchmarks/diffusion/REPORT.md, session 4).
at::Tensor rows_as_image(const at::Tensor& rows);
// The channels-last image [1, c, 1, n] back as rows [n, c] (a view when oneDNN kept the layout).
at::Tensor image_as_rows(const at::Tensor& image);

struct Linear {
  at::Tensor weight;  // [out, in]
  at::Tensor bias;    // [out] or undefined
  static Linear take(Weights& w, const std::string& prefix, int64_t in, int64_t out, bool bias = true);
  at::Tensor operator()(const at::Tensor& x) const;
};

struct Conv2d {
  at::Tensor weight;  // [out, in, k, k]
  at::Tensor bias;    // [out]
  int64_t stride = 1;
  int64_t padding = 0;
  static Conv2d take(Weights& w, const std::string& prefix, int64_t in, int64_t out, int64_t kernel,
                     int64_t stride = 1, int64_t padding = 0);
  at::Tensor operator()(const at::Tensor& x) const;
};

// 32 groups, affine.
struct GroupNorm {
  at::Tensor weight, bias;
  double eps = 1e-5;
  static GroupNorm take(Weights& w, const std::string& prefix, int64_t channels, double eps);
  at::Tensor operator()(const at::Tensor& x) const;
  // silu(groupnorm(x)), the pattern that opens every ResBlock half.
  at::Tensor silu(const at::Tensor& x) const;
};

struct LayerNorm {
  at::Tensor weight, bias;
  double eps = 1e-5;
  static LayerNorm take(Weights& w, const std::string& prefix, int64_t channels, double eps = 1e-5);
  at::Tensor operator()(const at::Tensor& x) const;
};

}  // namespace a3d::diffusion
