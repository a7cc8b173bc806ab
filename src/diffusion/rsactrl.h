// RSActrl posed-target generation (docs/rsactrl.md): V source views → DDIM inversion with the
// source prompt → time-shifted full-length denoising from depth d with the target prompt, rewired
// self-attention and source anchoring → V posed target views plus source reconstructions.
//
// Cost note: during the inversion both frames of a view carry the same latent and the same prompt,
// so the rewired attention gives the articulation frame exactly the source frame's output
// (docs/rsactrl.md, "Rewired self-attention"). The inversion therefore runs on the V source frames
// alone (plain MVDream multi-view attention over V views, num_frames = V) — half the UNet work of
// the doubled batch, the same trajectory.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "core/progress.h"
#include "diffusion/rsactrl_attention.h"
#include "diffusion/rsactrl_schedule.h"

namespace a3d::diffusion {

class MultiViewUNet;
class AutoencoderKL;
class MvDreamModel;

// The networks and tables one generation uses; not owned.
struct RsactrlModel {
  const MultiViewUNet* unet = nullptr;
  const AutoencoderKL* vae = nullptr;  // needs the encoder for images, the decoder for outputs
  std::vector<double> alphas_cumprod;  // ā, 1000 entries for MVDream
  double scale_factor = 0.18215;
};

// The parts of a loaded model directory (the VAE only when loaded; the UNet is required).
RsactrlModel rsactrl_model(const MvDreamModel& model);

enum class DepthMode {
  kFixed,            // options.depth
  kNoiseDifference,  // the paper's criterion from the inversion's own ε_c − ε_u (choose_depth)
  kSearch,           // the authors' code: one articulation per candidate depth, scored (§9.2)
};

std::string to_string(DepthMode mode);
DepthMode parse_depth_mode(const std::string& text);  // "fixed" | "noise-difference" | "search"

// How the search (DepthMode::kSearch) compares intermediates with the source prediction: in image
// space as the authors' code (decodes every intermediate: 2·(K+1)·V decodes per depth), or on the
// latents (no decodes; a documented deviation for when decoding dominates).
enum class SearchSpace { kImage, kLatent };

// The articulation depth when a request gives none: 0.7 of the sampling steps (35 of the default
// 50), rounded half up, within [1, steps]. Every entry point (server stages, tool commands)
// resolves steps through RsactrlOptions::set_steps, so one request gets one depth wherever it
// comes from.
constexpr int default_depth(int steps) {
  const int depth = (7 * steps + 5) / 10;
  return depth < 1 ? 1 : (depth > steps ? steps : depth);
}

struct RsactrlOptions {
  int steps = 50;
  double guidance = 10.0;            // articulation, all frames
  double inversion_guidance = 10.0;  // the authors invert with guidance too (1 = cond only)
  InversionMode inversion_mode = InversionMode::kAuthors;
  DepthMode depth_mode = DepthMode::kFixed;
  int depth = default_depth(50);
  NoiseDifferenceRule depth_rule;
  std::vector<int> search_depths = {5, 10, 15, 20, 25, 30, 35, 40, 45};
  SearchSpace search_space = SearchSpace::kImage;
  // After every articulation step: source ← w·source + (1 − w)·trajectory (1 = no anchoring).
  double anchor_weight = 0.5;
  // true: all `steps` sampling steps from τ_{K−1} whatever the depth (the authors' time shift);
  // false: from the start latent's nominal level under standard indexing (T[k] at ā(τ_k)), i.e.
  // the last min(K − d, K − 1) + 1 steps.
  bool time_shift = true;
  RewireSchedule rewire;
  RewireForm rewire_form = RewireForm::kEfficient;
  int preview_every = 0;  // 0 = no previews; k: decode the articulation x̂0 after every k-th step
  // A step count with the depth that goes with it (default_depth); an explicit depth is set after.
  void set_steps(int count) {
    steps = count;
    depth = default_depth(count);
  }
  // One guidance scale for the articulation and the inversion, as the authors use.
  void set_guidance(double scale) { guidance = inversion_guidance = scale; }
  void validate(int views) const;  // kInvalidArgument naming the option
};

// What the caller hands in. Contexts are text-encoder outputs [1, 77, context_dim].
struct RsactrlInputs {
  at::Tensor images;   // [V, 3, H, W] in [−1, 1]; or leave undefined and give `latents`
  at::Tensor latents;  // [V, 4, h, w] = scale·posterior mean (skips the encoder)
  at::Tensor cameras;  // [V, 16] MVDream conditioning vectors (render::Camera::conditioning)
  at::Tensor source_context, target_context, negative_context;
};

struct InversionResult {
  std::vector<at::Tensor> trajectory;  // T[0] (clean) … T[K], each [V, 4, h, w]
  // ‖ε_c − ε_u‖₂ per inversion step over the reference's whole N = 2V-frame batch half
  // (= √2 × the norm over the V evaluated frames, the two frames being equal), and the same as a
  // per-element RMS. Empty when guidance is 1 and no depth rule needs the unconditional branch.
  std::vector<double> noise_difference, noise_difference_rms;
  std::vector<at::Tensor> eps;  // the guided ε of each step (K entries)
};

struct ArticulationResult {
  int depth = 0;
  at::Tensor targets, sources;  // final latents [V, 4, h, w]
  at::Tensor source_pred_x0;    // x̂0 of the source frames at the last step
  // Recorded only when asked (the depth search): entry 0 the start latent, then every step.
  std::vector<at::Tensor> source_x, target_x, target_pred_x0;
  std::vector<at::Tensor> source_eps;  // guided ε of the source frames at each step (recorded)
  std::vector<double> noise_difference;  // per articulation step, over the 2V frames
  double attention_s = 0;                 // wall time of the rewired attn1 calls (norm1, projections, core)
};

struct RsactrlDiagnostics {
  int depth = 0;
  DepthMode depth_mode = DepthMode::kFixed;
  DepthChoice noise_rule;                 // filled for kNoiseDifference
  std::vector<DepthScore> search_scores;  // filled for kSearch
  std::vector<double> inversion_noise_difference, inversion_noise_difference_rms;
  std::vector<double> articulation_noise_difference;
  int64_t unet_calls = 0, unet_images = 0;  // forward passes and images through them
  double encode_s = 0, inversion_s = 0, articulation_s = 0, search_s = 0, decode_s = 0;
  double attention_s = 0;  // the rewired attn1 calls of the articulation (norm1, projections, core)
};

struct RsactrlResult {
  at::Tensor targets;  // [V, 3, H, W] decoded posed views, unclamped [−1, 1] range
  at::Tensor sources;  // [V, 3, H, W] source reconstructions
  at::Tensor target_latents, source_latents;
  RsactrlDiagnostics diagnostics;
};

struct Preview {
  int step = 0, total = 0;
  at::Tensor images;  // [V, 3, H, W] decoded articulation x̂0
};

struct RsactrlCallbacks {
  ProgressFn progress;  // stage "rsactrl", phase "inversion" | "articulation" | "depth-search"
  std::function<void(const Preview&)> preview;
  CancellationToken cancel;
};

// The two DDIM updates (η = 0). With the same ε, sampling_update with the step of index i + 1
// undoes inversion_update with the standard-mode step i exactly (up to float rounding).
at::Tensor inversion_update(const at::Tensor& x, const at::Tensor& eps, const InversionStep& step);
at::Tensor sampling_update(const at::Tensor& x, const at::Tensor& eps, const SamplingStep& step,
                           at::Tensor* pred_x0 = nullptr);

// 0.18215 · posterior mean of each image: [V, 3, H, W] → [V, 4, h, w].
at::Tensor encode_views(const RsactrlModel& model, const at::Tensor& images);
// z [V, 4, h, w] → images [V, 3, H, W] (unclamped).
at::Tensor decode_latents(const RsactrlModel& model, const at::Tensor& latents);

// The whole generation. Throws kInvalidArgument on inconsistent inputs, kCancelled /
// kDeadlineExceeded from the token within one UNet block.
RsactrlResult generate(const RsactrlModel& model, const RsactrlInputs& inputs,
                       const RsactrlOptions& options, const RsactrlCallbacks& callbacks = {});

// The two phases on their own, so an inversion can be cached and reused across target prompts.
InversionResult invert(const RsactrlModel& model, const at::Tensor& latents,
                       const at::Tensor& cameras, const at::Tensor& source_context,
                       const at::Tensor& negative_context, const RsactrlOptions& options,
                       const RsactrlCallbacks& callbacks = {});
ArticulationResult articulate(const RsactrlModel& model, const InversionResult& inversion,
                              const at::Tensor& cameras, const at::Tensor& target_context,
                              const at::Tensor& negative_context, const RsactrlOptions& options,
                              int depth, bool record_intermediates,
                              const RsactrlCallbacks& callbacks = {});

}  // namespace a3d::diffusion
