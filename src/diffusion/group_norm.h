// GroupNorm for bf16 activations: group statistics in f32/f64 read straight from the bf16 data,
// then one pass that writes the normalised, affine-transformed values in bf16.
//
// Why not ATen: libtorch 1.13's bf16 group_norm is off by ~10 % rel. L2 on channels-last input
// (measured against f32), and the f32 detour (widen, normalise in f32, round back) moves every
// activation through memory three more times: ~5 % of a bf16 UNet call (benchmarks/diffusion).
#pragma once

#include <ATen/ATen.h>

namespace a3d::diffusion {

// x: bf16 [N, C, *] in the contiguous layout or [N, C, H, W] channels-last (any other layout is
// made contiguous first); weight and bias: [C], any floating dtype. Returns bf16 in x's layout;
// with then_silu, silu(groupnorm(x)) rounded once.
at::Tensor group_norm_bf16(const at::Tensor& x, int64_t groups, const at::Tensor& weight, const at::Tensor& bias,
                           double eps, bool then_silu = false);

}  // namespace a3d::diffusion
