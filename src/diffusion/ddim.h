// The noise schedule and the DDIM sampler of MVDream (docs/diffusion.md, "Noise schedule and
// DDIM"): "linear in sqrt(beta)" betas, uniform DDIM timesteps with the +1 offset, the η-DDIM step
// with classifier-free guidance in the reference's [uncond; cond] batch order, and deterministic
// DDIM inversion.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <vector>

#include <ATen/ATen.h>

#include "core/progress.h"
#include "diffusion/attention.h"
#include "diffusion/config.h"
#include "diffusion/safetensors.h"

namespace a3d::diffusion {

class MultiViewUNet;

struct NoiseSchedule {
  at::Tensor betas_f64;           // [T] float64
  at::Tensor alphas_cumprod_f64;  // [T] float64
  at::Tensor alphas_cumprod;      // [T] float32 (the reference's buffer)
  static NoiseSchedule make(const ScheduleConfig& config);
};

// The 12 buffers of ldm's register_schedule (betas, alphas_cumprod, …, posterior_mean_coef2), in
// float64 then rounded to float32, under the checkpoint's unprefixed names.
NamedTensors schedule_buffers(const NoiseSchedule& schedule);

struct DdimSchedule {
  std::vector<int64_t> timesteps;  // ascending: 1, c+1, 2c+1, … (c = T / steps)
  std::vector<float> alphas;       // ā[τ_k]
  std::vector<float> alphas_prev;  // ā[τ_{k−1}], ā[0] for the first
  std::vector<float> sqrt_one_minus_alphas;
  std::vector<float> sigmas;  // η·sqrt((1−a_prev)/(1−a)·(1−a/a_prev))
  static DdimSchedule make(const NoiseSchedule& schedule, int steps, double eta = 0.0);
  size_t size() const { return timesteps.size(); }
};

// What one branch of the UNet sees: context [N, T, D], camera [N, camera_dim] or none, and the
// multi-view group size.
struct Conditioning {
  at::Tensor context;
  std::optional<at::Tensor> camera;
  int64_t num_frames = 1;
};

// Called before each UNet evaluation with the step number (0 = first evaluation) and the DDPM
// timestep; returns the self-attention hook for that evaluation (null for plain attention).
using StepHookFn = std::function<SelfAttentionHook(int step, int64_t timestep)>;

struct DdimOptions {
  int steps = 50;
  double guidance = 7.5;  // 1 = conditional branch only (no unconditional pass)
  double eta = 0.0;
  uint64_t seed = 0;      // noise for η > 0
  bool record_trajectory = false;
  StepHookFn hook_for_step;
  const CancellationToken* cancel = nullptr;
  ProgressFn progress;  // one event per step, stage "ddim"
};

struct DdimTrajectory {
  at::Tensor result;                // samples (sampling) or x_T (inversion)
  std::vector<int64_t> timesteps;   // in the order used
  at::Tensor x_steps;               // sampling: the input of each step [K, …]; inversion: [K+1, …] from x0
  at::Tensor pred_x0_steps;         // sampling only [K, …]
  at::Tensor model_out_steps;       // raw UNet outputs of each step (uncond rows first under CFG)
  at::Tensor eps_steps;             // the (guided) eps used at each step [K, …]
};

// DDIM sampling from x_T [N, C, h, w]. With guidance ≠ 1 `uncond` is required and each step runs
// one UNet call on [x; x] with [uncond; cond] conditioning (same cameras and num_frames).
DdimTrajectory ddim_sample(const MultiViewUNet& unet, const NoiseSchedule& schedule, const at::Tensor& x_T,
                           const Conditioning& cond, const std::optional<Conditioning>& uncond,
                           const DdimOptions& options);

// Deterministic inversion (η = 0) from x0 (0.18215 · posterior mean) at alpha level ā[0] to x_T,
// evaluating eps at the current latent and the target timestep (the goldens README equations).
DdimTrajectory ddim_invert(const MultiViewUNet& unet, const NoiseSchedule& schedule, const at::Tensor& x0,
                           const Conditioning& cond, const std::optional<Conditioning>& uncond,
                           const DdimOptions& options);

}  // namespace a3d::diffusion
