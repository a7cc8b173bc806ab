// `articulate3d-tool run-module`: run one module of a model directory on tensors read from a
// safetensors file and write its outputs, with the tensor names of the goldens README. It is how
// parity with the reference is proven and how a converted checkpoint is debugged.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "diffusion/precision.h"

namespace a3d::tools {

struct RunModuleRequest {
  std::string model_dir;
  std::string module;  // unet, vae-encode, vae-decode, text-encode, tokenize, ddim-sample, ddim-invert
  std::string inputs;  // safetensors (tokenize: JSON with "prompts" or "rows[i].prompt")
  std::string outputs;  // safetensors
  std::optional<int> steps;          // ddim-*: default 10
  std::optional<double> guidance;    // ddim-sample: 7.5, ddim-invert: 1
  std::optional<double> eta;         // ddim-sample: 0
  uint64_t seed = 0;                 // ddim-sample noise when eta > 0
  diffusion::Precision precision = diffusion::Precision::kF32;  // the goldens are f32; bf16/auto for speed
};

const std::vector<std::string>& run_module_names();

// Throws a3d::Error naming the module, the file and the missing or malformed tensor.
void run_module(const RunModuleRequest& request);

}  // namespace a3d::tools
