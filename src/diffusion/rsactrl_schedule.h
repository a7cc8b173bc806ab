// The noise-level bookkeeping of RSActrl (docs/rsactrl.md, "Inversion" and "Depth and time shift"):
// which (from, to) alpha pair each DDIM inversion step uses in either coefficient mode, which alpha
// pair each sampling step uses, and what noise level an inversion depth d starts the time-shifted
// denoising from.
//
// Inputs are the 1000-entry ā table and the ascending DDIM timestep list τ (docs/diffusion.md,
// "Noise schedule and DDIM"), so this module does not depend on how the schedule is built.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace a3d::diffusion {

enum class InversionMode {
  // The authors' fork: step i uses index j = −i as a Python index (j = 0, then K − i), so the
  // second step already jumps to (ā(τ_{K−1}), ā(T−1)). Needed for parity with their depths.
  kAuthors,
  // Current-level inversion: step i goes from ā(τ_i) to ā(τ_{i+1}) (the last to ā(T−1)).
  kStandard,
};

// "uniform" DDIM timesteps (docs/diffusion.md, "Noise schedule and DDIM"): c = T / S, τ = 1, c + 1,
// 2c + 1, … (< T before +1), without a last τ that reaches T (the ā table has no entry there). The
// one definition of τ: DdimSchedule::make uses it too.
std::vector<int64_t> uniform_ddim_timesteps(int64_t train_timesteps, int steps);

std::string to_string(InversionMode mode);
InversionMode parse_inversion_mode(const std::string& text);  // "authors" | "standard"

// One inversion step: the UNet is evaluated at `timestep` on x_i, then
// x_{i+1} = sqrt(b/a)·(x_i − sqrt(1 − a)·ε) + sqrt(1 − b)·ε.
struct InversionStep {
  int64_t timestep = 0;
  double a = 0, b = 0;
};

// One sampling step (η = 0): UNet at `timestep`, x̂0 = (x − sqrt(1 − a)·ε)/sqrt(a),
// x ← sqrt(a_prev)·x̂0 + sqrt(1 − a_prev)·ε.
struct SamplingStep {
  int64_t timestep = 0;
  double a = 0, a_prev = 0;
};

// Validates the table (values in (0, 1], non-increasing) and the timestep list (ascending,
// inside the table); errors are kInvalidArgument.
void check_schedule(const std::vector<double>& alphas_cumprod,
                    const std::vector<int64_t>& timesteps);

// K = timesteps.size() entries in execution order (i = 0 … K−1).
std::vector<InversionStep> inversion_steps(const std::vector<double>& alphas_cumprod,
                                           const std::vector<int64_t>& timesteps,
                                           InversionMode mode);

// K entries in execution order: step i uses index j = K − 1 − i (noisiest first); a_prev of the
// last step is ā(0) (not 1), as the reference sampler.
std::vector<SamplingStep> sampling_steps(const std::vector<double>& alphas_cumprod,
                                         const std::vector<int64_t>& timesteps);

// Idealised start point of depth d: after k = K − d inversion steps with ε taken as the true
// noise, x = signal·z + noise·ε; `equivalent_timestep` is the t whose ā/(1 − ā) is closest to
// signal²/noise² (in log space).
struct StartLevel {
  int depth = 0;
  int inversion_steps = 0;
  double signal = 1, noise = 0;
  int64_t equivalent_timestep = 0;
};

StartLevel start_level(const std::vector<double>& alphas_cumprod,
                       const std::vector<int64_t>& timesteps, InversionMode mode, int depth);

int64_t equivalent_timestep(const std::vector<double>& alphas_cumprod, double signal,
                            double noise);

// How the automatic depth (the paper's criterion, docs/rsactrl.md "Choosing the depth") turns the
// per-inversion-step noise differences D_k = ‖ε_c − ε_u‖ into a depth. D_k is measured on x_k at
// inversion step k.
struct NoiseDifferenceRule {
  // The documented rule: the text starts to steer the prediction where D_k first reaches the mean
  // of D over the whole inversion; the inversion has to go at least that deep for the target
  // prompt to be able to change the pose, and going further only discards more of the source.
  // So k* = the first step with D_k ≥ mean(D) (ties: the first), d = K − (k* + 1) (the latent after
  // step k* is T[k* + 1]); the result is clamped to [min_depth, max_depth].
  int min_depth = 5;
  int max_depth = 45;
};

struct DepthChoice {
  int depth = 0;
  int crossing_step = -1;  // k*, or −1 when no step reached the mean (then max_depth)
  double mean_difference = 0;
};

DepthChoice choose_depth(const std::vector<double>& noise_differences,
                         const NoiseDifferenceRule& rule);

// The code-backed search (docs/rsactrl.md, "Choosing the depth"): score(d) from the
// per-intermediate MSE curves.
struct DepthScore {
  int depth = 0;
  double mean = 0, std = 0, final = 0;
  int stable = 0;
  double score = 0;
};

// m_pred[t], m_latent[t] for t = 0 … K (the start latent and every step's intermediate).
DepthScore score_depth(int depth, const std::vector<double>& m_pred,
                       const std::vector<double>& m_latent);

// Steps 4–5 of §9.2: the argmin score, moved one depth deeper when that one scores within 1.2×.
// `scores` must be sorted by depth with a constant spacing.
int pick_searched_depth(const std::vector<DepthScore>& scores);

}  // namespace a3d::diffusion
