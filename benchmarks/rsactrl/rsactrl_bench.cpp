// RSActrl cost at full size: the rewired attn1 call of one articulation UNet call (efficient vs
// the authors' straightforward form vs plain 2V-frame attention), one inversion and one
// articulation DDIM step through the real driver, peak RSS. Speed does not depend on weight
// values, so seeded random weights stand in for the checkpoint. Wall and process CPU time are
// both printed: on a shared machine the CPU-time ratio is the one that means something.
//
//   bench_rsactrl [--views 8] [--threads 2] [--groups G] [--skip-steps] [--skip-straightforward-step]
//                 [--skip-vae] [--bf16] [--one-group] [--skip-attention]
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include <ATen/Parallel.h>
#include <fmt/format.h>

#include "core/clock.h"
#include "core/peak_rss.h"
#include "diffusion/config.h"
#include "diffusion/model.h"
#include "diffusion/rsactrl.h"
#include "diffusion/rsactrl_attention.h"
#include "diffusion/torch_threads.h"
#include "diffusion/unet.h"
#include "random_attn1.h"

using namespace a3d::diffusion;

namespace {

using a3d::peak_rss_gb;
using a3d::process_cpu_seconds;
using a3d::test::RandomAttn1;
using a3d::wall_seconds;

struct Level {
  const char* name;
  int64_t tokens, channels, layers;
};

struct Timing {
  double wall = 0, cpu = 0;
};

}  // namespace

int main(int argc, char** argv) {
  int views = 8, threads = 2;
  bool skip_steps = false, skip_straightforward_step = false, skip_vae = false, bf16 = false,
       one_group = false, skip_attention = false;
  // Guidance branches timed in section 1: the two branches are independent groups of the same
  // calls (projections and attention), so time is linear in them; on a loaded machine time one.
  int64_t timed_groups = 2;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--views") && i + 1 < argc) views = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--groups") && i + 1 < argc) timed_groups = std::atoll(argv[++i]);
    else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--skip-steps")) skip_steps = true;
    else if (!std::strcmp(argv[i], "--skip-vae")) skip_vae = true;
    else if (!std::strcmp(argv[i], "--skip-attention")) skip_attention = true;
    else if (!std::strcmp(argv[i], "--bf16")) bf16 = true;
    else if (!std::strcmp(argv[i], "--one-group")) one_group = true;
    else if (!std::strcmp(argv[i], "--skip-straightforward-step")) skip_straightforward_step = true;
  }
  a3d::ThreadSettings thread_settings;
  thread_settings.intra_op = threads;
  apply_torch_threads(thread_settings);  // also the tensor allocator settings every job gets
  const int64_t V = views, N = 2 * views, G = 2;  // G: the two guidance branches
  timed_groups = std::clamp<int64_t>(timed_groups, 1, G);
  const double group_scale = static_cast<double>(G) / timed_groups;
  fmt::print("# RSActrl benchmark: V = {}, {} threads, section 1 times {} of {} guidance groups\n\n",
             V, threads, timed_groups, G);

  if (!skip_attention) {
    // 1. The whole attn1 call (norm1 + to_q/to_k/to_v + core + to_out) of one articulation UNet
    // call, level by level (docs/diffusion.md "Self-attention call order" layer counts at 32×32
    // latents), with the chunk size the UNet would pick.
    const std::vector<Level> levels = {{"32x32", 1024, 320, 6}, {"16x16", 256, 640, 5},
                                       {"8x8", 64, 1280, 4}, {"4x4", 16, 1280, 1}};
    Timing eff_total, ref_total, plain_total, core_eff_total, core_ref_total, core_src_total;
    std::vector<std::string> core_rows;
    fmt::print("| level | layers | hidden per call | efficient s/layer (cpu) | straightforward s/layer "
               "(cpu) | plain 2V-frame s/layer (cpu) | ratio wall | ratio cpu |\n"
               "|---|---|---|---|---|---|---|---|\n");
    at::manual_seed(0);
    for (const Level& lv : levels) {
      const int64_t T = N * lv.tokens;
      const RandomAttn1 attn1(lv.channels, lv.channels / 64);
      const SelfAttentionOps ops = attn1.ops();
      const at::Tensor hidden = at::randn({timed_groups, T, lv.channels});
      // The chunk the UNet picks for the full call (same score-matrix budget).
      const int64_t chunk = choose_query_chunk(G * attn1.heads, T, T, int64_t{256} << 20);
      auto time_it = [&](auto&& fn) {
        if (lv.tokens < 1024) fn();  // warm-up (allocator, OpenMP pool); level 0 is long enough
        const int reps = lv.tokens >= 256 ? 1 : (lv.tokens >= 64 ? 2 : 10);
        const double w0 = wall_seconds(), c0 = process_cpu_seconds();
        for (int r = 0; r < reps; ++r) fn();
        return Timing{group_scale * (wall_seconds() - w0) / reps, group_scale * (process_cpu_seconds() - c0) / reps};
      };
      const Timing eff = time_it([&] {
        return rsactrl_self_attention_call(hidden, ops, V, lv.tokens, true, RewireForm::kEfficient, chunk);
      });
      const Timing ref = time_it([&] {
        return rsactrl_self_attention_call(hidden, ops, V, lv.tokens, true, RewireForm::kStraightforward,
                                           chunk);
      });
      const Timing plain = time_it([&] {
        const at::Tensor x = ops.norm(hidden);
        return ops.output(attention(ops.query(x), ops.key(x), ops.value(x), 0.125, chunk));
      });
      // The attention core alone (q, k, v already projected), split into the part both forms share
      // (source frames attending to the source frames) and the rewired articulation part.
      const at::Tensor q = at::randn({timed_groups * attn1.heads, T, 64}), k = at::randn_like(q),
                       v = at::randn_like(q);
      auto source_rows = [&](const at::Tensor& x) {
        return x.view({x.size(0), V, 2, lv.tokens, 64}).select(2, 0).reshape({x.size(0), V * lv.tokens, 64});
      };
      const at::Tensor qs = source_rows(q), ks = source_rows(k), vs = source_rows(v);
      const Timing core_eff = time_it([&] {
        return rsactrl_self_attention(q, k, v, V, lv.tokens, true, RewireForm::kEfficient, chunk);
      });
      const Timing core_ref = time_it([&] {
        return rsactrl_self_attention(q, k, v, V, lv.tokens, true, RewireForm::kStraightforward, chunk);
      });
      const Timing core_src = time_it([&] { return attention(qs, ks, vs, 0.125, chunk); });
      const Timing art_eff{core_eff.wall - core_src.wall, core_eff.cpu - core_src.cpu};
      const Timing art_ref{core_ref.wall - core_src.wall, core_ref.cpu - core_src.cpu};
      core_rows.push_back(fmt::format(
          "| {} | {:.3f} ({:.3f}) | {:.3f} ({:.3f}) | {:.3f} ({:.3f}) | {:.2f}x | {:.2f}x | {:.2f}x |",
          lv.name, core_eff.wall, core_eff.cpu, core_ref.wall, core_ref.cpu, core_src.wall, core_src.cpu,
          core_ref.cpu / core_eff.cpu, art_ref.wall / art_eff.wall, art_ref.cpu / art_eff.cpu));
      for (auto [total, t] : {std::pair{&core_eff_total, core_eff}, {&core_ref_total, core_ref},
                              {&core_src_total, core_src}}) {
        total->wall += t.wall * lv.layers;
        total->cpu += t.cpu * lv.layers;
      }
      for (auto [total, t] : {std::pair{&eff_total, eff}, {&ref_total, ref}, {&plain_total, plain}}) {
        total->wall += t.wall * lv.layers;
        total->cpu += t.cpu * lv.layers;
      }
      fmt::print("| {} | {} | [{}, {}, {}] | {:.3f} ({:.3f}) | {:.3f} ({:.3f}) | {:.3f} ({:.3f}) | {:.2f}x | "
                 "{:.2f}x |\n", lv.name, lv.layers, G, T, lv.channels, eff.wall, eff.cpu, ref.wall, ref.cpu,
                 plain.wall, plain.cpu, ref.wall / eff.wall, ref.cpu / eff.cpu);
      std::fflush(stdout);
    }
    fmt::print("\nattn1 calls per articulation UNet call: efficient {:.2f} s (cpu {:.2f}), straightforward "
               "{:.2f} s (cpu {:.2f}); ratio {:.2f}x wall, {:.2f}x cpu; plain 2V-frame attn1 {:.2f} s (cpu {:.2f})\n",
               eff_total.wall, eff_total.cpu, ref_total.wall, ref_total.cpu, ref_total.wall / eff_total.wall,
               ref_total.cpu / eff_total.cpu, plain_total.wall, plain_total.cpu);
    fmt::print("\nAttention core only (q, k, v projected), s/layer (cpu); the source part is the same in both "
               "forms, the articulation part is what the rewiring changes:\n\n"
               "| level | efficient | straightforward | source part | ratio cpu | articulation part ratio wall | "
               "articulation part ratio cpu |\n|---|---|---|---|---|---|---|\n");
    for (const std::string& row : core_rows) fmt::print("{}\n", row);
    const double art_eff_cpu = core_eff_total.cpu - core_src_total.cpu, art_ref_cpu = core_ref_total.cpu - core_src_total.cpu;
    const double art_eff_wall = core_eff_total.wall - core_src_total.wall,
                 art_ref_wall = core_ref_total.wall - core_src_total.wall;
    fmt::print("\nattention core per articulation UNet call: efficient {:.2f} s (cpu {:.2f}), straightforward {:.2f} s "
               "(cpu {:.2f}), source part {:.2f} s (cpu {:.2f}); whole core ratio {:.2f}x cpu; rewired articulation "
               "attention ratio {:.2f}x wall, {:.2f}x cpu (FLOP ratio V = {})\n",
               core_eff_total.wall, core_eff_total.cpu, core_ref_total.wall, core_ref_total.cpu, core_src_total.wall,
               core_src_total.cpu, core_ref_total.cpu / core_eff_total.cpu, art_ref_wall / art_eff_wall,
               art_ref_cpu / art_eff_cpu, V);
    fmt::print("peak RSS after attention: {:.2f} GB\n\n", peak_rss_gb());
    std::fflush(stdout);
  }
  if (skip_steps) return 0;

  if (one_group) {
    // 2'. On a loaded machine: the UNet calls of one guidance branch only (the two branches are
    // independent groups of the same batch, so a step costs twice this): inversion = V source
    // frames, num_frames V, plain attention; articulation = 2V frames, num_frames 2V, rewired.
    ModelParts parts;
    parts.vae_encoder = parts.vae_decoder = parts.text = parts.tokenizer = false;
    if (bf16) parts.precision = Precision::kBF16;
    double t0 = wall_seconds();
    const MvDreamModel model = MvDreamModel::random(full_size_config(), 42, parts);
    fmt::print("model ({}) built in {:.1f} s, peak RSS {:.2f} GB\n", bf16 ? "bf16" : "f32", wall_seconds() - t0,
               peak_rss_gb());
    at::manual_seed(1);
    auto unet_call = [&](int64_t frames, const SelfAttentionHook& hook) {
      const at::Tensor x = at::randn({frames, 4, 32, 32}), t = at::full({frames}, 501, at::kLong);
      const at::Tensor ctx = at::randn({frames, 77, 1024}), cam = at::randn({frames, 16});
      const double w0 = wall_seconds(), c0 = process_cpu_seconds();
      const at::Tensor eps = model.unet().forward(x, t, ctx, cam, frames, hook);
      return Timing{wall_seconds() - w0, process_cpu_seconds() - c0};
    };
    const Timing inv = unet_call(V, nullptr);
    fmt::print("inversion, one branch (UNet batch {}, num_frames {}): {:.1f} s (cpu {:.1f}); step = 2x; "
               "peak RSS {:.2f} GB\n", V, V, inv.wall, inv.cpu, peak_rss_gb());
    std::fflush(stdout);
    auto timer_eff = std::make_shared<AttentionTimer>();
    const Timing art = unet_call(N, make_rsactrl_hook({}, 0, RewireForm::kEfficient, timer_eff));
    fmt::print("articulation, one branch, efficient (UNet batch {}, num_frames {}): {:.1f} s (cpu {:.1f}; "
               "attn1 calls {:.1f} s); step = 2x; peak RSS {:.2f} GB\n", N, N, art.wall, art.cpu,
               timer_eff->seconds, peak_rss_gb());
    std::fflush(stdout);
    double gen = 2 * (50 * inv.wall + 50 * art.wall), gen_cpu = 2 * (50 * inv.cpu + 50 * art.cpu);
    if (!skip_straightforward_step) {
      auto timer_ref = std::make_shared<AttentionTimer>();
      const Timing ref = unet_call(N, make_rsactrl_hook({}, 0, RewireForm::kStraightforward, timer_ref));
      fmt::print("articulation, one branch, straightforward: {:.1f} s (cpu {:.1f}; attn1 calls {:.1f} s); "
                 "end-to-end step ratio {:.2f}x wall, {:.2f}x cpu\n", ref.wall, ref.cpu, timer_ref->seconds,
                 ref.wall / art.wall, ref.cpu / art.cpu);
    }
    fmt::print("\nextrapolated 50 + 50 steps (UNet only): {:.0f} s = {:.1f} min wall, {:.0f} cpu-s\n", gen,
               gen / 60, gen_cpu);
    fmt::print("peak RSS {:.2f} GB\n", peak_rss_gb());
    return 0;
  }

  // 2. One DDIM step of each phase through the driver (steps = 1: one inversion step, one
  // articulation step from depth 0), full-size UNet with seeded random weights; VAE encode of the
  // V views and decode of the 2V outputs (targets + source reconstructions), as generate() runs.
  ModelParts parts;
  parts.text = parts.tokenizer = false;
  parts.vae_encoder = parts.vae_decoder = !skip_vae;
  if (bf16) parts.precision = Precision::kBF16;
  double t0 = wall_seconds();
  const MvDreamModel model = MvDreamModel::random(full_size_config(), 42, parts);
  fmt::print("model ({}) built in {:.1f} s, peak RSS {:.2f} GB\n", bf16 ? "bf16" : "f32", wall_seconds() - t0,
             peak_rss_gb());
  const RsactrlModel rsactrl = rsactrl_model(model);
  at::manual_seed(1);
  const at::Tensor cameras = at::randn({V, 16});
  const at::Tensor ctx_src = at::randn({1, 77, 1024}), ctx_tgt = at::randn({1, 77, 1024}),
                   ctx_neg = at::randn({1, 77, 1024});
  double encode = 0, decode = 0;
  at::Tensor latents = at::randn({V, 4, 32, 32}) * 0.8;
  if (!skip_vae) {
    const at::Tensor images = at::rand({V, 3, 256, 256}) * 2 - 1;
    double w0 = wall_seconds(), c0 = process_cpu_seconds();
    latents = encode_views(rsactrl, images);
    encode = wall_seconds() - w0;
    fmt::print("VAE encode of {} views: {:.1f} s (cpu {:.1f}), peak RSS {:.2f} GB\n", V, encode,
               process_cpu_seconds() - c0, peak_rss_gb());
    w0 = wall_seconds(), c0 = process_cpu_seconds();
    const at::Tensor decoded = decode_latents(rsactrl, at::cat({latents, latents}));
    decode = wall_seconds() - w0;
    fmt::print("VAE decode of {} latents: {:.1f} s (cpu {:.1f}), peak RSS {:.2f} GB\n", 2 * V, decode,
               process_cpu_seconds() - c0, peak_rss_gb());
    std::fflush(stdout);
  }
  RsactrlOptions options;
  options.steps = 1;  // K = 1: τ = [1]
  options.depth_mode = DepthMode::kNoiseDifference;  // the norms are part of what is timed
  options.depth_rule = {0, 1};

  t0 = wall_seconds();
  double c0 = process_cpu_seconds();
  const InversionResult inv = invert(rsactrl, latents, cameras, ctx_src, ctx_neg, options);
  const double inversion_step = wall_seconds() - t0;
  fmt::print("inversion step (UNet batch {} = {} source frames x CFG, num_frames {}): {:.1f} s (cpu {:.1f}), "
             "peak RSS {:.2f} GB\n", 2 * V, V, V, inversion_step, process_cpu_seconds() - c0, peak_rss_gb());
  std::fflush(stdout);

  auto articulation_step = [&](RewireForm form, double* attention_s, double* cpu) {
    RsactrlOptions o = options;
    o.rewire_form = form;
    const double start = wall_seconds(), cpu_start = process_cpu_seconds();
    const ArticulationResult r = articulate(rsactrl, inv, cameras, ctx_tgt, ctx_neg, o, 0, false);
    *attention_s = r.attention_s;
    *cpu = process_cpu_seconds() - cpu_start;
    return wall_seconds() - start;
  };
  double att_eff = 0, att_ref = 0, cpu_eff = 0, cpu_ref = 0;
  const double art_eff = articulation_step(RewireForm::kEfficient, &att_eff, &cpu_eff);
  fmt::print("articulation step, efficient (UNet batch {} = 2V frames x CFG, num_frames {}): {:.1f} s "
             "(cpu {:.1f}; attn1 calls {:.1f} s), peak RSS {:.2f} GB\n", 4 * V, N, art_eff, cpu_eff, att_eff,
             peak_rss_gb());
  std::fflush(stdout);
  double art_ref = -1;
  if (!skip_straightforward_step) {
    art_ref = articulation_step(RewireForm::kStraightforward, &att_ref, &cpu_ref);
    fmt::print("articulation step, straightforward: {:.1f} s (cpu {:.1f}; attn1 calls {:.1f} s; attn1 ratio "
               "{:.2f}x, end-to-end step ratio {:.2f}x wall, {:.2f}x cpu)\n", art_ref, cpu_ref, att_ref,
               att_ref / att_eff, art_ref / art_eff, cpu_ref / cpu_eff);
  }
  const double gen = 50 * inversion_step + 50 * art_eff + encode + decode;
  fmt::print("\nextrapolated 50 + 50 steps + encode + decode: {:.0f} s = {:.1f} min", gen, gen / 60);
  if (art_ref > 0) {
    const double gen_ref = 50 * inversion_step + 50 * art_ref + encode + decode;
    fmt::print("; straightforward articulation {:.0f} s = {:.1f} min (ratio {:.2f}x)", gen_ref, gen_ref / 60,
               gen_ref / gen);
  }
  fmt::print("\npeak RSS {:.2f} GB\n", peak_rss_gb());
  return 0;
}
