#include "diffusion/precision.h"

#include <cpuid.h>

#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::diffusion {

std::string to_string(Precision precision) {
  switch (precision) {
    case Precision::kF32: return "f32";
    case Precision::kBF16: return "bf16";
    case Precision::kAuto: return "auto";
  }
  return "unknown";
}

Precision parse_precision(std::string_view text) {
  if (text == "f32") return Precision::kF32;
  if (text == "bf16") return Precision::kBF16;
  if (text == "auto") return Precision::kAuto;
  invalid_argument("precision '{}' is not one of f32, bf16, auto", text);
}

CpuFeatures detect_cpu_features() {
  CpuFeatures cpu;
  unsigned eax = 0, ebx = 0, ecx = 0, edx = 0;
  // Leaf 7 sub-leaf 0: EDX bit 22 = AMX-BF16; sub-leaf 1: EAX bit 5 = AVX512_BF16.
  if (__get_cpuid_count(7, 0, &eax, &ebx, &ecx, &edx) != 0) {
    cpu.amx_bf16 = ((edx >> 22) & 1u) != 0;
    const unsigned max_subleaf = eax;
    if (max_subleaf >= 1 && __get_cpuid_count(7, 1, &eax, &ebx, &ecx, &edx) != 0)
      cpu.avx512_bf16 = ((eax >> 5) & 1u) != 0;
  }
  return cpu;
}

std::string to_string(const CpuFeatures& cpu) {
  return fmt::format("avx512_bf16 {}, amx_bf16 {}", cpu.avx512_bf16 ? "yes" : "no", cpu.amx_bf16 ? "yes" : "no");
}

Precision resolve_precision(Precision requested, const CpuFeatures& cpu) {
  if (requested != Precision::kAuto) return requested;
  if (cpu.has_native_bf16()) {
    spdlog::info("precision auto: bf16 (CPU has {})", to_string(cpu));
    return Precision::kBF16;
  }
  spdlog::info("precision auto: f32, the CPU has no native bf16 ({})", to_string(cpu));
  return Precision::kF32;
}

at::ScalarType compute_dtype(Precision resolved) {
  switch (resolved) {
    case Precision::kF32: return at::kFloat;
    case Precision::kBF16: return at::kBFloat16;
    case Precision::kAuto: break;
  }
  invalid_argument("compute_dtype: precision must be resolved first (got {})", to_string(resolved));
}

}  // namespace a3d::diffusion
