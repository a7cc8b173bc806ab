// Diffusion-room commands: init-weights (a seeded random model directory of any config) and
// run-module (one module of a model directory on tensors from a safetensors file).
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include "args.h"
#include "commands.h"
#include "core/error.h"
#include "diffusion/config.h"
#include "diffusion/model.h"
#include "diffusion/precision.h"
#include "diffusion/torch_threads.h"
#include "run_module.h"

namespace a3d::tools {

namespace {

void apply_threads(const Args& args) {
  ThreadSettings threads;
  threads.intra_op = args.get_int("threads", 0);
  if (threads.intra_op < 0) invalid_argument("--threads must be >= 0");
  diffusion::apply_torch_threads(threads);
}

}  // namespace

int cmd_init_weights(const std::vector<std::string>& argv) {
  Args args(argv);
  args.allow_only({"config", "seed", "out", "vocab", "threads"});
  apply_threads(args);
  const diffusion::ModelConfig config = diffusion::named_model_config(args.require("config"));
  const int seed = args.get_int("seed", 0);
  if (seed < 0) invalid_argument("--seed must be >= 0");
  const std::string out = args.require("out");
  const size_t keys = diffusion::write_random_model(config, static_cast<uint64_t>(seed), out, args.get("vocab", ""));
  std::printf("wrote %s: %zu tensors (seed %d)\n", out.c_str(), keys, seed);
  return 0;
}

int cmd_run_module(const std::vector<std::string>& argv) {
  Args args(argv);
  args.allow_only({"model", "module", "inputs", "outputs", "steps", "guidance", "eta", "seed", "threads", "precision"});
  apply_threads(args);
  RunModuleRequest r;
  r.model_dir = args.require("model");
  r.module = args.require("module");
  r.inputs = args.require("inputs");
  r.outputs = args.require("outputs");
  r.precision = diffusion::parse_precision(args.get("precision", "f32"));
  if (args.has("steps")) r.steps = args.get_int("steps", 10);
  if (args.has("guidance")) r.guidance = args.get_double("guidance", 7.5);
  if (args.has("eta")) r.eta = args.get_double("eta", 0.0);
  const int seed = args.get_int("seed", 0);
  if (seed < 0) invalid_argument("--seed must be >= 0");
  r.seed = static_cast<uint64_t>(seed);
  run_module(r);
  std::printf("wrote %s\n", r.outputs.c_str());
  return 0;
}

}  // namespace a3d::tools
