// The compute precision of a model: f32 (exact, what the parity tests pin), bf16 (weights
// converted once at load, activations bf16 through convolutions, linears and attention matmuls)
// or auto (bf16 where the processor has native bf16 dot products, f32 elsewhere).
#pragma once

#include <string>
#include <string_view>

#include <ATen/ATen.h>

namespace a3d::diffusion {

enum class Precision { kF32, kBF16, kAuto };

// "f32" | "bf16" | "auto".
std::string to_string(Precision precision);
// Inverse of to_string; kInvalidArgument names the bad value and the accepted ones.
Precision parse_precision(std::string_view text);

// The processor's bf16 capabilities, as CPUID reports them.
struct CpuFeatures {
  bool avx512_bf16 = false;  // AVX512_BF16 (vdpbf16ps): Zen 4, Cooper Lake, Sapphire Rapids
  bool amx_bf16 = false;     // AMX-BF16 tiles: Sapphire Rapids and later
  bool has_native_bf16() const { return avx512_bf16 || amx_bf16; }
};
CpuFeatures detect_cpu_features();
std::string to_string(const CpuFeatures& cpu);

// kAuto → kBF16 when `cpu` has native bf16, else kF32 (one log line says why); others unchanged.
Precision resolve_precision(Precision requested, const CpuFeatures& cpu);
inline Precision resolve_precision(Precision requested) {
  return resolve_precision(requested, detect_cpu_features());
}

// The dtype weights and activations take under a resolved precision (kAuto is an error).
at::ScalarType compute_dtype(Precision resolved);

}  // namespace a3d::diffusion
