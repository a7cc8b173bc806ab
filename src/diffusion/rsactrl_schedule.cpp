#include "diffusion/rsactrl_schedule.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "core/error.h"

namespace a3d::diffusion {

std::vector<int64_t> uniform_ddim_timesteps(int64_t train_timesteps, int steps) {
  if (steps < 1 || steps > train_timesteps)
    invalid_argument("DDIM steps {} outside [1, {}]", steps, train_timesteps);
  const int64_t c = train_timesteps / steps;
  std::vector<int64_t> tau;
  for (int64_t t = 0; t < train_timesteps; t += c) tau.push_back(t + 1);
  // A last τ = T has no entry in ā (the reference would index past its table): drop it, which
  // leaves exactly `steps` timesteps (e.g. 3 steps: 1, 334, 667).
  if (tau.back() >= train_timesteps) tau.pop_back();
  return tau;
}

std::string to_string(InversionMode mode) {
  return mode == InversionMode::kAuthors ? "authors" : "standard";
}

InversionMode parse_inversion_mode(const std::string& text) {
  if (text == "authors") return InversionMode::kAuthors;
  if (text == "standard") return InversionMode::kStandard;
  invalid_argument("inversion mode '{}' is not 'authors' or 'standard'", text);
}

void check_schedule(const std::vector<double>& alphas_cumprod,
                    const std::vector<int64_t>& timesteps) {
  if (alphas_cumprod.size() < 2) invalid_argument("schedule: ā table has {} entries", alphas_cumprod.size());
  for (size_t t = 0; t < alphas_cumprod.size(); ++t) {
    const double a = alphas_cumprod[t];
    if (!(a > 0.0 && a <= 1.0) || (t > 0 && a > alphas_cumprod[t - 1]))
      invalid_argument("schedule: ā[{}] = {} is not in (0, 1] and non-increasing", t, a);
  }
  if (timesteps.empty()) invalid_argument("schedule: no DDIM timesteps");
  for (size_t i = 0; i < timesteps.size(); ++i) {
    const int64_t t = timesteps[i];
    if (t < 0 || t >= static_cast<int64_t>(alphas_cumprod.size()) ||
        (i > 0 && t <= timesteps[i - 1]))
      invalid_argument("schedule: DDIM timestep {} (index {}) is outside [0, {}) or not ascending",
                       t, i, alphas_cumprod.size());
  }
}

namespace {

// "next" alpha of index k (the co-author's definition): ā(τ_{k+1}), the last one ā(T − 1).
double next_alpha(const std::vector<double>& ac, const std::vector<int64_t>& tau, size_t k) {
  return k + 1 < tau.size() ? ac[tau[k + 1]] : ac.back();
}

}  // namespace

std::vector<InversionStep> inversion_steps(const std::vector<double>& alphas_cumprod,
                                           const std::vector<int64_t>& timesteps,
                                           InversionMode mode) {
  check_schedule(alphas_cumprod, timesteps);
  const size_t K = timesteps.size();
  std::vector<InversionStep> steps(K);
  for (size_t i = 0; i < K; ++i) {
    const size_t j = mode == InversionMode::kStandard ? i : (i == 0 ? 0 : K - i);
    steps[i] = {timesteps[i], alphas_cumprod[timesteps[j]], next_alpha(alphas_cumprod, timesteps, j)};
  }
  return steps;
}

std::vector<SamplingStep> sampling_steps(const std::vector<double>& alphas_cumprod,
                                         const std::vector<int64_t>& timesteps) {
  check_schedule(alphas_cumprod, timesteps);
  const size_t K = timesteps.size();
  std::vector<SamplingStep> steps(K);
  for (size_t i = 0; i < K; ++i) {
    const size_t j = K - 1 - i;
    steps[i] = {timesteps[j], alphas_cumprod[timesteps[j]],
                j == 0 ? alphas_cumprod[0] : alphas_cumprod[timesteps[j - 1]]};
  }
  return steps;
}

int64_t equivalent_timestep(const std::vector<double>& alphas_cumprod, double signal,
                            double noise) {
  if (noise <= 0) return 0;
  const double target = std::log(signal * signal / (noise * noise));
  int64_t best = 0;
  double best_gap = std::numeric_limits<double>::infinity();
  for (size_t t = 0; t < alphas_cumprod.size(); ++t) {
    const double a = alphas_cumprod[t];
    const double gap = std::abs(std::log(a / (1.0 - a)) - target);
    if (gap < best_gap) best_gap = gap, best = static_cast<int64_t>(t);
  }
  return best;
}

StartLevel start_level(const std::vector<double>& alphas_cumprod,
                       const std::vector<int64_t>& timesteps, InversionMode mode, int depth) {
  const int K = static_cast<int>(timesteps.size());
  if (depth < 0 || depth > K) invalid_argument("inversion depth {} is outside [0, {}]", depth, K);
  const std::vector<InversionStep> steps = inversion_steps(alphas_cumprod, timesteps, mode);
  StartLevel level;
  level.depth = depth;
  level.inversion_steps = K - depth;
  for (int i = 0; i < level.inversion_steps; ++i) {
    const double a = steps[i].a, b = steps[i].b, r = std::sqrt(b / a);
    level.signal *= r;
    level.noise = r * level.noise + std::sqrt(1.0 - b) - r * std::sqrt(1.0 - a);
  }
  level.equivalent_timestep = equivalent_timestep(alphas_cumprod, level.signal, level.noise);
  return level;
}

DepthChoice choose_depth(const std::vector<double>& noise_differences,
                         const NoiseDifferenceRule& rule) {
  const int K = static_cast<int>(noise_differences.size());
  if (K == 0) invalid_argument("automatic depth: no noise differences recorded");
  if (rule.min_depth < 0 || rule.max_depth > K || rule.min_depth > rule.max_depth)
    invalid_argument("automatic depth: depth bounds [{}, {}] are not inside [0, {}]", rule.min_depth,
                     rule.max_depth, K);
  for (double d : noise_differences)
    if (!std::isfinite(d)) invalid_argument("automatic depth: a noise difference is not finite");
  DepthChoice choice;
  choice.mean_difference =
      std::accumulate(noise_differences.begin(), noise_differences.end(), 0.0) / K;
  int depth = rule.max_depth;
  for (int k = 0; k < K; ++k) {
    if (noise_differences[k] >= choice.mean_difference) {
      choice.crossing_step = k;
      depth = K - (k + 1);
      break;
    }
  }
  choice.depth = std::clamp(depth, rule.min_depth, rule.max_depth);
  return choice;
}

DepthScore score_depth(int depth, const std::vector<double>& m_pred,
                       const std::vector<double>& m_latent) {
  if (m_pred.empty() || m_pred.size() != m_latent.size())
    invalid_argument("depth search: MSE curves of depth {} have sizes {} and {}", depth,
                     m_pred.size(), m_latent.size());
  const size_t n = m_pred.size();
  std::vector<double> delta(n);
  for (size_t t = 0; t < n; ++t) delta[t] = std::abs(m_pred[t] - m_latent[t]);
  DepthScore s;
  s.depth = depth;
  s.mean = std::accumulate(delta.begin(), delta.end(), 0.0) / n;
  double var = 0;
  for (double d : delta) var += (d - s.mean) * (d - s.mean);
  s.std = std::sqrt(var / n);  // numpy's default (population) std
  s.final = delta.back();
  s.stable = static_cast<int>(std::count_if(delta.begin(), delta.end(), [](double d) { return d < 0.1; }));
  s.score = 0.3 * s.mean + 0.2 * s.std + 0.3 / (s.stable + 1) + 0.2 * s.final;
  return s;
}

int pick_searched_depth(const std::vector<DepthScore>& scores) {
  if (scores.empty()) invalid_argument("depth search: no depths scored");
  size_t best = 0;
  for (size_t i = 1; i < scores.size(); ++i)
    if (scores[i].score < scores[best].score) best = i;
  if (best + 1 == scores.size()) return scores[best].depth;
  const double ratio = scores[best + 1].score / scores[best].score;
  return ratio < 1.2 ? scores[best + 1].depth : scores[best].depth;
}

}  // namespace a3d::diffusion
