// The text-mode Articulate job on the embedded sample with seeded random weights (speed does not
// depend on weight values): time per stage for one prompt, then N prompts sharing one inversion
// (articulate_prompts) against N independent uncached jobs (the straightforward pipeline: every
// prompt renders, encodes and inverts again). Wall and process CPU time are both printed: on a
// shared machine the CPU-time ratios are the ones that mean something.
//
//   bench_pipeline --model DIR [--views 8] [--steps 2] [--prompts 10] [--threads 2]
//                  [--precision f32|bf16|auto] [--one-pass]
//
// --one-pass (for the full-size model, where one UNet call takes minutes): no warm-up job and no
// straightforward loop; one articulate_prompts call over the N prompts is timed stage by stage, and
// the one-prompt, N-prompt and straightforward costs and the 50 + 50-step generation are derived
// from those measured stage times (the derivation is printed).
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

bool has_flag(int argc, char** argv, const char* name) {
  for (int i = 1; i < argc; ++i)
    if (std::strcmp(argv[i], name) == 0) return true;
  return false;
}

double stage_seconds(const std::vector<pipeline::StageTiming>& timings, const std::string& stage) {
  double s = 0;
  for (const auto& t : timings)
    if (t.stage == stage) s += t.seconds;
  return s;
}

double total_seconds(const std::vector<pipeline::StageTiming>& timings) {
  double s = 0;
  for (const auto& t : timings) s += t.seconds;
  return s;
}

void print_stages(const std::vector<pipeline::StageTiming>& timings) {
  for (const auto& t : timings) std::printf("  %-13s %9.3f s\n", t.stage.c_str(), t.seconds);
}

// The full-size form: one shared-inversion call, everything else derived from its stage times.
int run_one_pass(render::Renderer& renderer, const diffusion::MvDreamModel& model, const asset::Asset& asset,
                 const std::vector<std::string>& prompt_list, const pipeline::ArticulateOptions& options,
                 const pipeline::TextModeOptions& text, const keypoints::KeypointModels& keypoint_models) {
  const int steps = text.rsactrl.steps;
  Clock clock;
  const auto multi = pipeline::articulate_prompts(renderer, model, asset, prompt_list, options, text, nullptr,
                                                  keypoint_models);
  const auto [wall, cpu] = clock.lap();
  const int n = static_cast<int>(multi.prompts.size());
  std::printf("\n%d prompts, one shared inversion: %.1f s wall, %.1f s CPU\n", n, wall, cpu);
  for (int i = 0; i < n; ++i) {
    const auto& r = multi.prompts[i];
    std::printf("prompt %d (%s; %lld UNet calls, %lld images):\n", i, r.text.inversion_ran ? "inverts" : "cached",
                static_cast<long long>(r.text.unet_calls), static_cast<long long>(r.text.unet_images));
    print_stages(r.job.timings);
  }
  if (n < 2) return 0;
  // Prompt 0 carries the whole uncached job (source side included); prompts 1.. only their own part.
  const auto& first = multi.prompts[0].job.timings;
  const double one = total_seconds(first);
  double extra = 0, art = 0;
  for (int i = 1; i < n; ++i) {
    extra += total_seconds(multi.prompts[i].job.timings);
    art += stage_seconds(multi.prompts[i].job.timings, "articulation");
  }
  extra /= (n - 1);
  art /= (n - 1);
  std::printf("\nmeasured, %d inversion + %d articulation steps: one prompt uncached %.1f s (source side %.1f s: "
              "render, encode, source keypoints, inversion); each further prompt %.1f s (mean of prompts 1..%d)\n",
              steps, steps, one, one - extra, extra, n - 1);
  // Inversion and articulation run `steps` UNet calls each (the articulation is time-shifted but
  // full length); scale those two stages linearly to 50 steps.
  const double inv = stage_seconds(first, "inversion"), art0 = stage_seconds(first, "articulation");
  const double one50 = one - inv - art0 + (inv + art0) * 50.0 / steps;
  const double extra50 = extra - art + art * 50.0 / steps;
  std::printf("derived at 50 + 50 steps (UNet stages scaled by 50/%d): one prompt %.0f s = %.1f min; "
              "each extra prompt %.0f s = %.1f min\n", steps, one50, one50 / 60, extra50, extra50 / 60);
  for (int m : {1, 10}) {
    const double shared = one50 + (m - 1) * extra50, naive = m * one50;
    std::printf("  %2d prompts: shared source side %.1f min, straightforward (every prompt renders, encodes and "
                "inverts) %.1f min, ratio %.2fx\n", m, shared / 60, naive / 60, naive / shared);
  }
  return 0;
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
  diffusion::ModelParts parts;
  parts.precision = diffusion::parse_precision(arg(argc, argv, "--precision", "f32"));
  const bool one_pass = has_flag(argc, argv, "--one-pass");
  const diffusion::MvDreamModel model = diffusion::MvDreamModel::load(model_dir, parts);
  std::printf("model %s loaded in %.1f s (%s)\n", model_dir.c_str(), load_clock.lap().first,
              diffusion::to_string(model.precision()).c_str());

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

  if (one_pass) return run_one_pass(*renderer, model, asset, prompt_list, options, text, keypoint_models);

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
