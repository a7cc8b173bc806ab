// The text-mode Articulate job on the embedded sample with seeded random weights (speed does not
// depend on weight values): time per stage for one prompt, then N prompts sharing one inversion
// (articulate_prompts) against N independent uncached jobs (the straightforward pipeline: every
// prompt renders, encodes and inverts again). Wall and process CPU time are both printed: on a
// shared machine the CPU-time ratios are the ones that mean something.
//
//   bench_pipeline --model DIR [--views 8] [--steps 2] [--prompts 10] [--threads 2]
//
// DIR: a model directory with its vocabulary, e.g. a seeded random one from
// `articulate3d-tool init-weights --config tiny|full --seed 1 --vocab VOCAB --out DIR`.
#include <cstdio>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "asset/sample.h"
#include "core/clock.h"
#include "core/threads.h"
#include "diffusion/model.h"
#include "diffusion/torch_threads.h"
#include "pipeline/text_mode.h"

using namespace a3d;

namespace {

using a3d::process_cpu_seconds;
using a3d::wall_seconds;

struct Clock {
  double wall = wall_seconds(), cpu = process_cpu_seconds();
  std::pair<double, double> lap() const { return {wall_seconds() - wall, process_cpu_seconds() - cpu}; }
};

std::string arg(int argc, char** argv, const char* name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i)
    if (std::strcmp(argv[i], name) == 0) return argv[i + 1];
  return fallback;
}

void print_stages(const std::vector<pipeline::StageTiming>& timings) {
  for (const auto& t : timings) std::printf("  %-13s %9.3f s\n", t.stage.c_str(), t.seconds);
}

}  // namespace

int main(int argc, char** argv) {
  const int views = std::stoi(arg(argc, argv, "--views", "8"));
  const int steps = std::stoi(arg(argc, argv, "--steps", "2"));
  const int prompts = std::stoi(arg(argc, argv, "--prompts", "10"));
  ThreadSettings threads;
  threads.intra_op = std::stoi(arg(argc, argv, "--threads", "2"));
  diffusion::apply_torch_threads(threads);

  Clock load_clock;
  const std::string model_dir = arg(argc, argv, "--model", "");
  if (model_dir.empty()) {
    std::fprintf(stderr, "bench_pipeline: --model DIR is required (a model directory with a vocabulary;\n"
                         "  articulate3d-tool init-weights --config tiny --vocab VOCAB --out DIR writes one)\n");
    return 2;
  }
  const diffusion::MvDreamModel model = diffusion::MvDreamModel::load(model_dir);
  std::printf("model %s loaded in %.1f s\n", model_dir.c_str(), load_clock.lap().first);

  const asset::Asset asset = asset::make_sample_asset();
  auto renderer = render::Renderer::create();
  pipeline::ArticulateOptions options;
  options.views = views;
  options.image_size = static_cast<int>(model.config().unet.image_size * model.vae().downsample_factor());
  // Random-weight targets are noise: the classical matcher finds nothing there, the features method
  // (the resident UNet, as a server runs it) always pairs some points, so every stage runs.
  options.keypoints.method = keypoints::Method::kFeatures;
  keypoints::KeypointModels keypoint_models;
  keypoint_models.features = pipeline::resident_feature_extractor(model);
  pipeline::TextModeOptions text;
  text.source_prompt = "a quadruped";
  text.rsactrl.steps = steps;
  text.rsactrl.depth = std::max(1, steps - 1);
  std::vector<std::string> prompt_list;
  for (int i = 0; i < prompts; ++i) prompt_list.push_back(fmt::format("a quadruped, pose number {}", i));
  std::printf("V = %d, %d px, %d inversion + %d articulation steps, %d prompts, %d threads\n", views,
              options.image_size, steps, steps, prompts, threads.intra_op);

  // Warm-up (first-touch allocations, renderer pipelines), not counted.
  pipeline::articulate_prompt(*renderer, model, asset, "warm-up", options, text, nullptr, keypoint_models);

  Clock one_clock;
  const auto one = pipeline::articulate_prompt(*renderer, model, asset, prompt_list[0], options, text, nullptr, keypoint_models);
  const auto [one_wall, one_cpu] = one_clock.lap();
  std::printf("\none prompt (uncached): %.2f s wall, %.2f s CPU, %lld UNet calls\n", one_wall, one_cpu,
              static_cast<long long>(one.text.unet_calls));
  print_stages(one.job.timings);

  Clock multi_clock;
  const auto multi = pipeline::articulate_prompts(*renderer, model, asset, prompt_list, options, text, nullptr, keypoint_models);
  const auto [multi_wall, multi_cpu] = multi_clock.lap();
  std::printf("\n%d prompts, one shared inversion (articulate_prompts): %.2f s wall, %.2f s CPU\n", prompts,
              multi_wall, multi_cpu);
  print_stages(multi.timings);

  Clock naive_clock;
  std::map<std::string, double> naive_stages;
  for (const auto& p : prompt_list) {
    const auto r = pipeline::articulate_prompt(*renderer, model, asset, p, options, text, nullptr, keypoint_models);
    for (const auto& t : r.job.timings) naive_stages[t.stage] += t.seconds;
  }
  const auto [naive_wall, naive_cpu] = naive_clock.lap();
  std::printf("\n%d prompts, straightforward (no cache, every job inverts): %.2f s wall, %.2f s CPU\n", prompts,
              naive_wall, naive_cpu);
  for (const auto& [stage, s] : naive_stages) std::printf("  %-13s %9.3f s\n", stage.c_str(), s);

  const double per_extra_wall = prompts > 1 ? (multi_wall - one_wall) / (prompts - 1) : 0;
  const double per_extra_cpu = prompts > 1 ? (multi_cpu - one_cpu) / (prompts - 1) : 0;
  std::printf("\ncost per extra prompt: %.2f s wall, %.2f s CPU (one prompt: %.2f s wall, %.2f s CPU)\n",
              per_extra_wall, per_extra_cpu, one_wall, one_cpu);
  std::printf("straightforward / shared: %.2fx wall, %.2fx CPU\n", naive_wall / multi_wall, naive_cpu / multi_cpu);
  return 0;
}
