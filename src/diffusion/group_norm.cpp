#include "diffusion/group_norm.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "core/error.h"

// The loops below are built for AVX-512, AVX2 and baseline x86-64 and picked at load time by the
// CPU (GCC function multi-versioning): the project builds for baseline x86-64, whose 4-wide SSE2
// ran them ~3x slower than ATen's AVX-512 kernels for the same pass.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define A3D_VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define A3D_VECTOR_CLONES
#endif

namespace a3d::diffusion {

namespace {

// bf16 ↔ f32 by their bits, written so the compiler vectorises the loops (c10::BFloat16's
// rounding has a NaN branch that stops it; a NaN activation is lost either way).
inline float widen(uint16_t bits) {
  const uint32_t u = static_cast<uint32_t>(bits) << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

inline uint16_t round_to_bf16(float f) {  // round to nearest, ties to even
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  u += 0x7FFFu + ((u >> 16) & 1u);
  return static_cast<uint16_t>(u >> 16);
}

struct Moments {
  double sum = 0, squares = 0;
};

// Sums of a run of bf16 values in 16 independent f32 lanes (a vectorisable reduction: f32
// addition may not be reordered otherwise), folded into f64 every block, which keeps f32's
// rounding far below bf16's.
A3D_VECTOR_CLONES Moments moments_of(const uint16_t* x, int64_t count) {
  constexpr int64_t kLanes = 16, kBlock = 64 * kLanes;
  Moments m;
  for (int64_t start = 0; start < count; start += kBlock) {
    const int64_t end = std::min(count, start + kBlock);
    float s[kLanes] = {}, q[kLanes] = {};
    int64_t i = start;
    for (; i + kLanes <= end; i += kLanes)
      for (int64_t lane = 0; lane < kLanes; ++lane) {
        const float v = widen(x[i + lane]);
        s[lane] += v;
        q[lane] += v * v;
      }
    for (; i < end; ++i) {
      const float v = widen(x[i]);
      s[0] += v;
      q[0] += v * v;
    }
    for (int64_t lane = 0; lane < kLanes; ++lane) {
      m.sum += s[lane];
      m.squares += q[lane];
    }
  }
  return m;
}

// Per-channel sums over rows [begin, end) of a channels-last [rows, C] block, added into f64.
A3D_VECTOR_CLONES void add_channel_moments(const uint16_t* x, int64_t channels, int64_t begin, int64_t end,
                                           double* sums, double* squares) {
  constexpr int64_t kBlockRows = 256;
  std::vector<float> s(channels), q(channels);
  for (int64_t start = begin; start < end; start += kBlockRows) {
    std::fill(s.begin(), s.end(), 0.0f);
    std::fill(q.begin(), q.end(), 0.0f);
    for (int64_t r = start; r < std::min(end, start + kBlockRows); ++r) {
      const uint16_t* row = x + r * channels;
      for (int64_t c = 0; c < channels; ++c) {
        const float v = widen(row[c]);
        s[c] += v;
        q[c] += v * v;
      }
    }
    for (int64_t c = 0; c < channels; ++c) {
      sums[c] += s[c];
      squares[c] += q[c];
    }
  }
}

// silu(v) = v·sigmoid(v) with e = e^−|v| from 2^(−|v|·log2 e) split into 2^n (the exponent bits)
// and a degree-6 polynomial for 2^f, f in [−0.5, 0.5]; |v| is capped at 87 (e stays normal) and
// the sigmoid is 1/(1+e) or e/(1+e) by v's sign. Relative error ≤ 4e-6 down to v = −80 (below,
// the result is < 1e-33 either way). Only integer comparisons and selects, so GCC vectorises the
// loop (std::exp is a library call; float clamps would need -fno-trapping-math and ran slower).
inline float silu_of(float v) {
  uint32_t u;
  std::memcpy(&u, &v, sizeof u);
  constexpr uint32_t kBits87 = 0x42AE0000u;  // 87.0f; positive floats order as their bits do
  uint32_t magnitude_bits = u & 0x7FFFFFFFu;
  magnitude_bits = magnitude_bits < kBits87 ? magnitude_bits : kBits87;  // (std::min stops the vectoriser)
  float magnitude;
  std::memcpy(&magnitude, &magnitude_bits, sizeof magnitude);
  const float t = -magnitude * 1.44269504088896341f;
  constexpr float kRound = 12582912.0f;  // 1.5·2²³: t + kRound − kRound rounds t to an integer
  const float n = (t + kRound) - kRound;
  const float f = t - n;
  float p = 1.535336188319500e-4f;
  p = p * f + 1.339887440266574e-3f;
  p = p * f + 9.618437357674640e-3f;
  p = p * f + 5.550332471162809e-2f;
  p = p * f + 2.402264791363012e-1f;
  p = p * f + 6.931472028550421e-1f;
  p = p * f + 1.0f;
  const int32_t exponent_bits = (static_cast<int32_t>(n) + 127) << 23;
  float power;
  std::memcpy(&power, &exponent_bits, sizeof power);
  const float e = p * power;
  uint32_t e_bits;
  std::memcpy(&e_bits, &e, sizeof e_bits);
  const uint32_t negative = 0u - (u >> 31);
  const uint32_t numerator_bits = (negative & e_bits) | (~negative & 0x3F800000u);  // e or 1.0f
  float numerator;
  std::memcpy(&numerator, &numerator_bits, sizeof numerator);
  return v * numerator / (1.0f + e);
}

// stride 0: one scale/shift for the run (contiguous layout); 1: one per element (channels-last row).
// SiLU, when asked for, is applied in f32 before the one rounding to bf16.
A3D_VECTOR_CLONES void affine_run(const uint16_t* x, int64_t count, const float* scale, const float* shift,
                                  int64_t stride, bool then_silu, uint16_t* y) {
  if (!then_silu) {
    for (int64_t i = 0; i < count; ++i) y[i] = round_to_bf16(widen(x[i]) * scale[i * stride] + shift[i * stride]);
    return;
  }
  for (int64_t i = 0; i < count; ++i) {
    const float v = widen(x[i]) * scale[i * stride] + shift[i * stride];
    y[i] = round_to_bf16(silu_of(v));
  }
}

}  // namespace

at::Tensor group_norm_bf16(const at::Tensor& x, int64_t groups, const at::Tensor& weight, const at::Tensor& bias,
                           double eps, bool then_silu) {
  if (x.scalar_type() != at::kBFloat16 || x.dim() < 2)
    invalid_argument("group_norm_bf16: needs a bf16 [N, C, ...] tensor, got {} {}", c10::toString(x.scalar_type()),
                     x.dim());
  const int64_t n = x.size(0), channels = x.size(1);
  if (groups <= 0 || channels % groups != 0 || weight.numel() != channels || bias.numel() != channels)
    invalid_argument("group_norm_bf16: {} channels, {} groups, weight {} and bias {} values", channels, groups,
                     weight.numel(), bias.numel());
  const bool channels_last = x.dim() == 4 && !x.is_contiguous() && x.is_contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor in = channels_last ? x : x.contiguous();
  at::Tensor out = at::empty_like(in, channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous);
  if (in.numel() == 0) return out;
  const int64_t spatial = in.numel() / (n * channels), per_group = channels / groups;
  const auto* src = reinterpret_cast<const uint16_t*>(in.data_ptr());
  auto* dst = reinterpret_cast<uint16_t*>(out.data_ptr());

  // Sums per (sample, channel group).
  std::vector<Moments> moments(n * groups);
  if (!channels_last) {
    at::parallel_for(0, n * groups, 1, [&](int64_t begin, int64_t end) {
      for (int64_t i = begin; i < end; ++i) moments[i] = moments_of(src + i * per_group * spatial, per_group * spatial);
    });
  } else {
    // Rows of C channels; each task sums a band of rows of one sample per channel.
    const int64_t bands = std::max<int64_t>(1, std::min<int64_t>(spatial / 64, 2 * at::get_num_threads()));
    std::vector<double> sums(n * bands * channels, 0.0), squares(n * bands * channels, 0.0);
    at::parallel_for(0, n * bands, 1, [&](int64_t begin, int64_t end) {
      for (int64_t task = begin; task < end; ++task) {
        const int64_t sample = task / bands, band = task % bands;
        add_channel_moments(src + sample * spatial * channels, channels, spatial * band / bands,
                            spatial * (band + 1) / bands, &sums[task * channels], &squares[task * channels]);
      }
    });
    for (int64_t sample = 0; sample < n; ++sample)
      for (int64_t band = 0; band < bands; ++band)
        for (int64_t c = 0; c < channels; ++c) {
          Moments& m = moments[sample * groups + c / per_group];
          m.sum += sums[(sample * bands + band) * channels + c];
          m.squares += squares[(sample * bands + band) * channels + c];
        }
  }

  // y = x·scale + shift per (sample, channel): scale = γ/σ, shift = β − µ·scale.
  const at::Tensor gamma = weight.to(at::kDouble).contiguous(), beta = bias.to(at::kDouble).contiguous();
  const double* g = gamma.data_ptr<double>();
  const double* b = beta.data_ptr<double>();
  const double count = static_cast<double>(per_group * spatial);
  std::vector<float> scale(n * channels), shift(n * channels);
  for (int64_t sample = 0; sample < n; ++sample)
    for (int64_t c = 0; c < channels; ++c) {
      const Moments& m = moments[sample * groups + c / per_group];
      const double mean = m.sum / count, variance = std::max(0.0, m.squares / count - mean * mean);
      const double a = g[c] / std::sqrt(variance + eps);
      scale[sample * channels + c] = static_cast<float>(a);
      shift[sample * channels + c] = static_cast<float>(b[c] - mean * a);
    }

  if (!channels_last) {
    at::parallel_for(0, n * channels, 1, [&](int64_t begin, int64_t end) {
      for (int64_t i = begin; i < end; ++i)
        affine_run(src + i * spatial, spatial, &scale[i], &shift[i], 0, then_silu, dst + i * spatial);
    });
  } else {
    at::parallel_for(0, n * spatial, 64, [&](int64_t begin, int64_t end) {
      for (int64_t row = begin; row < end; ++row) {
        const int64_t sample = row / spatial;
        affine_run(src + row * channels, channels, &scale[sample * channels], &shift[sample * channels], 1, then_silu,
                   dst + row * channels);
      }
    });
  }
  return out;
}

}  // namespace a3d::diffusion
