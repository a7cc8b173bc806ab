#include "diffusion/ddim.h"

#include <cmath>

#include <ATen/CPUGeneratorImpl.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "diffusion/rsactrl_schedule.h"
#include "diffusion/shape.h"
#include "diffusion/unet.h"

namespace a3d::diffusion {

namespace {

void check_conditioning(const Conditioning& c, int64_t n, const char* which) {
  if (!c.context.defined() || c.context.dim() != 3 || c.context.size(0) != n)
    invalid_argument("ddim: {} context must be [{}, T, D], got {}", which, n,
                     c.context.defined() ? shape_of(c.context) : std::string("none"));
  if (c.camera && (c.camera->dim() != 2 || c.camera->size(0) != n))
    invalid_argument("ddim: {} camera must have {} rows, got {}", which, n, shape_of(*c.camera));
  if (c.num_frames < 1 || n % c.num_frames != 0)
    invalid_argument("ddim: {} num_frames {} does not divide the batch {}", which, c.num_frames, n);
}

// The (guided) eps at x and timestep t. Under CFG the UNet sees [x; x] with [uncond; cond].
at::Tensor guided_eps(const MultiViewUNet& unet, const at::Tensor& x, int64_t t, const Conditioning& cond,
                      const std::optional<Conditioning>& uncond, double guidance, const SelfAttentionHook& hook,
                      const CancellationToken* cancel, at::Tensor* raw) {
  const int64_t n = x.size(0);
  const at::Tensor ts = at::full({n}, t, at::TensorOptions().dtype(at::kLong));
  if (guidance == 1.0) {
    at::Tensor out = unet.forward(x, ts, cond.context, cond.camera, cond.num_frames, hook, cancel);
    if (raw) *raw = out;
    return out;
  }
  std::optional<at::Tensor> camera;
  if (cond.camera) camera = at::cat({*uncond->camera, *cond.camera});
  const at::Tensor out = unet.forward(at::cat({x, x}), at::cat({ts, ts}), at::cat({uncond->context, cond.context}),
                                      camera, cond.num_frames, hook, cancel);
  if (raw) *raw = out;
  const at::Tensor e_u = out.narrow(0, 0, n), e_c = out.narrow(0, n, n);
  return e_u + (e_c - e_u) * guidance;
}

void validate(const at::Tensor& x, const Conditioning& cond, const std::optional<Conditioning>& uncond,
              const DdimOptions& options, const char* what) {
  if (x.dim() != 4 || x.size(0) == 0) invalid_argument("{}: latents must be [N, C, h, w], got {}", what, shape_of(x));
  if (!std::isfinite(options.guidance)) invalid_argument("{}: guidance must be finite", what);
  if (!(options.eta >= 0.0 && options.eta <= 10.0)) invalid_argument("{}: eta {} is outside [0, 10]", what, options.eta);
  check_conditioning(cond, x.size(0), "conditional");
  if (options.guidance != 1.0) {
    if (!uncond) invalid_argument("{}: guidance {} needs an unconditional context", what, options.guidance);
    check_conditioning(*uncond, x.size(0), "unconditional");
    if (uncond->num_frames != cond.num_frames)
      invalid_argument("{}: num_frames differ between branches ({} vs {})", what, uncond->num_frames, cond.num_frames);
    if (cond.camera.has_value() != uncond->camera.has_value())
      invalid_argument("{}: both branches need a camera, or neither", what);
  }
}

void report(const DdimOptions& options, const StageClock& clock, int step, int total, const char* phase, int64_t t) {
  if (!options.progress) return;
  ProgressEvent e = clock.event(step, total, phase);
  e.metrics["timestep"] = static_cast<double>(t);
  options.progress(e);
}

}  // namespace

NoiseSchedule NoiseSchedule::make(const ScheduleConfig& c) {
  NoiseSchedule s;
  const auto f64 = at::TensorOptions().dtype(at::kDouble);
  s.betas_f64 = at::linspace(std::sqrt(c.linear_start), std::sqrt(c.linear_end), c.timesteps, f64).pow(2);
  s.alphas_cumprod_f64 = at::cumprod(1.0 - s.betas_f64, 0);
  s.alphas_cumprod = s.alphas_cumprod_f64.to(at::kFloat);
  return s;
}

NamedTensors schedule_buffers(const NoiseSchedule& s) {
  // As ldm's register_schedule with v_posterior = 0.
  const at::Tensor betas = s.betas_f64, ac = s.alphas_cumprod_f64;
  const at::Tensor ac_prev = at::cat({at::ones({1}, ac.options()), ac.narrow(0, 0, ac.size(0) - 1)});
  const at::Tensor post_var = betas * (1.0 - ac_prev) / (1.0 - ac);
  const std::pair<const char*, at::Tensor> values[] = {
      {"betas", betas},
      {"alphas_cumprod", ac},
      {"alphas_cumprod_prev", ac_prev},
      {"sqrt_alphas_cumprod", ac.sqrt()},
      {"sqrt_one_minus_alphas_cumprod", (1.0 - ac).sqrt()},
      {"log_one_minus_alphas_cumprod", (1.0 - ac).log()},
      {"sqrt_recip_alphas_cumprod", (1.0 / ac).sqrt()},
      {"sqrt_recipm1_alphas_cumprod", (1.0 / ac - 1.0).sqrt()},
      {"posterior_variance", post_var},
      {"posterior_log_variance_clipped", at::log(at::clamp_min(post_var, 1e-20))},
      {"posterior_mean_coef1", betas * ac_prev.sqrt() / (1.0 - ac)},
      {"posterior_mean_coef2", (1.0 - ac_prev) * (1.0 - betas).sqrt() / (1.0 - ac)}};
  NamedTensors out;
  for (const auto& [name, t] : values) out.emplace_back(name, t.to(at::kFloat));
  return out;
}

DdimSchedule DdimSchedule::make(const NoiseSchedule& schedule, int steps, double eta) {
  DdimSchedule d;
  d.timesteps = uniform_ddim_timesteps(schedule.alphas_cumprod.size(0), steps);
  const float* ac = schedule.alphas_cumprod.data_ptr<float>();
  for (size_t k = 0; k < d.timesteps.size(); ++k) {
    const float a = ac[d.timesteps[k]];
    const float a_prev = k == 0 ? ac[0] : ac[d.timesteps[k - 1]];
    d.alphas.push_back(a);
    d.alphas_prev.push_back(a_prev);
    d.sqrt_one_minus_alphas.push_back(std::sqrt(1.0f - a));
    const double ad = a, apd = a_prev;
    d.sigmas.push_back(static_cast<float>(eta * std::sqrt((1.0 - apd) / (1.0 - ad) * (1.0 - ad / apd))));
  }
  return d;
}

DdimTrajectory ddim_sample(const MultiViewUNet& unet, const NoiseSchedule& schedule, const at::Tensor& x_T,
                           const Conditioning& cond, const std::optional<Conditioning>& uncond,
                           const DdimOptions& options) {
  validate(x_T, cond, uncond, options, "ddim sample");
  const DdimSchedule d = DdimSchedule::make(schedule, options.steps, options.eta);
  const int total = static_cast<int>(d.size());
  auto gen = at::make_generator<at::CPUGeneratorImpl>(options.seed);
  std::vector<at::Tensor> xs, x0s, raws, epss;
  at::Tensor x = x_T.to(at::kFloat).contiguous();
  StageClock clock("ddim");
  for (int i = 0; i < total; ++i) {
    const int k = total - 1 - i;
    const int64_t t = d.timesteps[k];
    if (options.cancel) options.cancel->throw_if_cancelled("ddim sampling");
    const SelfAttentionHook hook = options.hook_for_step ? options.hook_for_step(i, t) : nullptr;
    at::Tensor raw;
    const at::Tensor e = guided_eps(unet, x, t, cond, uncond, options.guidance, hook, options.cancel, &raw).to(at::kFloat);
    const float a_t = d.alphas[k], a_prev = d.alphas_prev[k], sigma = d.sigmas[k];
    const at::Tensor pred_x0 = (x - e * d.sqrt_one_minus_alphas[k]) / std::sqrt(a_t);
    at::Tensor x_prev = pred_x0 * std::sqrt(a_prev) + e * std::sqrt(1.0f - a_prev - sigma * sigma);
    if (sigma > 0) x_prev = x_prev + at::randn(x.sizes(), gen, x.options()) * sigma;
    if (options.record_trajectory) {
      xs.push_back(x);
      x0s.push_back(pred_x0);
      raws.push_back(raw.to(at::kFloat));
      epss.push_back(e);
    }
    x = x_prev;
    report(options, clock, i + 1, total, "sample", t);
  }
  DdimTrajectory out;
  out.result = x;
  out.timesteps.assign(d.timesteps.rbegin(), d.timesteps.rend());
  if (options.record_trajectory) {
    out.x_steps = at::stack(xs);
    out.pred_x0_steps = at::stack(x0s);
    out.model_out_steps = at::stack(raws);
    out.eps_steps = at::stack(epss);
  }
  spdlog::debug("ddim: sampled {} steps, guidance {}, eta {} in {:.1f} s", total, options.guidance, options.eta,
                clock.elapsed_s());
  return out;
}

DdimTrajectory ddim_invert(const MultiViewUNet& unet, const NoiseSchedule& schedule, const at::Tensor& x0,
                           const Conditioning& cond, const std::optional<Conditioning>& uncond,
                           const DdimOptions& options) {
  validate(x0, cond, uncond, options, "ddim invert");
  const DdimSchedule d = DdimSchedule::make(schedule, options.steps, 0.0);
  const int total = static_cast<int>(d.size());
  std::vector<at::Tensor> xs, raws, epss;
  at::Tensor x = x0.to(at::kFloat).contiguous();
  if (options.record_trajectory) xs.push_back(x);
  StageClock clock("ddim");
  for (int i = 0; i < total; ++i) {
    const int64_t t = d.timesteps[i];
    if (options.cancel) options.cancel->throw_if_cancelled("ddim inversion");
    const SelfAttentionHook hook = options.hook_for_step ? options.hook_for_step(i, t) : nullptr;
    at::Tensor raw;
    const at::Tensor e = guided_eps(unet, x, t, cond, uncond, options.guidance, hook, options.cancel, &raw).to(at::kFloat);
    const float a_t = d.alphas[i], a_s = d.alphas_prev[i];
    const at::Tensor x0_hat = (x - e * std::sqrt(1.0f - a_s)) / std::sqrt(a_s);
    x = x0_hat * std::sqrt(a_t) + e * std::sqrt(1.0f - a_t);
    if (options.record_trajectory) {
      xs.push_back(x);
      raws.push_back(raw.to(at::kFloat));
      epss.push_back(e);
    }
    report(options, clock, i + 1, total, "invert", t);
  }
  DdimTrajectory out;
  out.result = x;
  out.timesteps = d.timesteps;
  if (options.record_trajectory) {
    out.x_steps = at::stack(xs);
    out.model_out_steps = at::stack(raws);
    out.eps_steps = at::stack(epss);
  }
  return out;
}

}  // namespace a3d::diffusion
