// An attn1 module with seeded random weights (LayerNorm with affine terms, bias-free q/k/v, biased
// out), exposed as the ops the UNet hands to a whole-call SelfAttentionHook. Shared by the
// rewiring tests and bench_rsactrl, so both exercise the same module shape.
#pragma once

#include <cstdint>

#include <ATen/ATen.h>

#include "diffusion/attention.h"

namespace a3d::test {

struct RandomAttn1 {
  int64_t channels, heads;
  at::Tensor norm_w, norm_b, wq, wk, wv, wo, bo;

  // Draws from ATen's global generator: seed it (at::manual_seed) before constructing.
  RandomAttn1(int64_t c, int64_t h)
      : channels(c), heads(h), norm_w(at::randn({c}) * 0.5 + 1), norm_b(at::randn({c}) * 0.1),
        wq(at::randn({c, c}) * 0.7), wk(at::randn({c, c}) * 0.7), wv(at::randn({c, c}) * 0.5),
        wo(at::randn({c, c}) * 0.5), bo(at::randn({c}) * 0.1) {}

  at::Tensor split(const at::Tensor& x) const {
    return x.view({x.size(0), x.size(1), heads, channels / heads})
        .permute({0, 2, 1, 3})
        .reshape({x.size(0) * heads, x.size(1), channels / heads});
  }
  at::Tensor merge(const at::Tensor& o) const {
    return o.view({o.size(0) / heads, heads, o.size(1), o.size(2)})
        .permute({0, 2, 1, 3})
        .reshape({o.size(0) / heads, o.size(1), channels});
  }
  diffusion::SelfAttentionOps ops() const {
    diffusion::SelfAttentionOps ops;
    ops.norm = [this](const at::Tensor& x) { return at::layer_norm(x, {channels}, norm_w, norm_b); };
    ops.query = [this](const at::Tensor& x) { return split(at::linear(x, wq)); };
    ops.key = [this](const at::Tensor& x) { return split(at::linear(x, wk)); };
    ops.value = [this](const at::Tensor& x) { return split(at::linear(x, wv)); };
    ops.output = [this](const at::Tensor& o) { return at::linear(merge(o), wo, bo); };
    return ops;
  }
};

}  // namespace a3d::test
