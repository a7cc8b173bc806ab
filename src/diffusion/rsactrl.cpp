#include "diffusion/rsactrl.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/shape.h"
#include "diffusion/unet.h"
#include "diffusion/vae.h"

namespace a3d::diffusion {

std::string to_string(DepthMode mode) {
  switch (mode) {
    case DepthMode::kFixed: return "fixed";
    case DepthMode::kNoiseDifference: return "noise-difference";
    case DepthMode::kSearch: return "search";
  }
  return "?";
}

DepthMode parse_depth_mode(const std::string& text) {
  if (text == "fixed") return DepthMode::kFixed;
  if (text == "noise-difference") return DepthMode::kNoiseDifference;
  if (text == "search") return DepthMode::kSearch;
  invalid_argument("depth mode '{}' is not 'fixed', 'noise-difference' or 'search'", text);
}

void RsactrlOptions::validate(int views) const {
  if (views < 1 || views > 32) invalid_argument("rsactrl: {} views (allowed 1…32)", views);
  if (steps < 1 || steps > 1000) invalid_argument("rsactrl: steps {} outside [1, 1000]", steps);
  if (!std::isfinite(guidance) || !std::isfinite(inversion_guidance))
    invalid_argument("rsactrl: guidance scales must be finite");
  if (!(anchor_weight >= 0.0 && anchor_weight <= 1.0))
    invalid_argument("rsactrl: anchor weight {} outside [0, 1]", anchor_weight);
  if (preview_every < 0) invalid_argument("rsactrl: preview_every {} is negative", preview_every);
  if (depth_mode == DepthMode::kSearch) {
    if (search_depths.empty()) invalid_argument("rsactrl: depth search without candidate depths");
    for (size_t i = 1; i < search_depths.size(); ++i)
      if (search_depths[i] <= search_depths[i - 1])
        invalid_argument("rsactrl: search depths must be ascending");
  }
  rewire.validate();
}

namespace {

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Counts UNet work, checks cancellation and turns steps into progress events whose ETA covers the
// whole planned run (UNet image evaluations are the unit of work: inversion and articulation steps
// differ by 2× in batch).
class Tracker {
 public:
  Tracker(const RsactrlCallbacks& callbacks, int64_t planned_images)
      : callbacks_(callbacks), planned_images_(planned_images),
        start_(std::chrono::steady_clock::now()) {}

  at::Tensor unet(const RsactrlModel& model, const at::Tensor& x, int64_t timestep,
                  const at::Tensor& context, const at::Tensor& camera, int64_t num_frames,
                  const SelfAttentionHook& hook) {
    callbacks_.cancel.throw_if_cancelled("rsactrl generation");
    const at::Tensor t = at::full({x.size(0)}, timestep, at::TensorOptions().dtype(at::kLong));
    at::Tensor eps = model.unet->forward(x, t, context, camera, num_frames, hook, &callbacks_.cancel);
    ++calls_;
    images_ += x.size(0);
    return eps;
  }

  void step(const std::string& phase, int step, int total, std::map<std::string, double> metrics) {
    callbacks_.cancel.throw_if_cancelled("rsactrl generation");
    if (!callbacks_.progress) return;
    ProgressEvent e;
    e.stage = "rsactrl";
    e.phase = phase;
    e.step = step;
    e.total = total;
    e.elapsed_s = seconds_since(start_);
    const int64_t left = planned_images_ - images_;
    e.eta_s = images_ > 0 && left >= 0 ? e.elapsed_s * static_cast<double>(left) / images_ : -1.0;
    metrics["unet_evals"] = static_cast<double>(calls_);
    metrics["unet_images"] = static_cast<double>(images_);
    e.metrics = std::move(metrics);
    callbacks_.progress(e);
  }

  void plan_more(int64_t images) { planned_images_ += images; }
  const RsactrlCallbacks& callbacks() const { return callbacks_; }
  int64_t calls() const { return calls_; }
  int64_t images() const { return images_; }
  AttentionTimer& attention_timer() { return *timer_; }
  const std::shared_ptr<AttentionTimer>& timer() const { return timer_; }

 private:
  const RsactrlCallbacks& callbacks_;
  int64_t planned_images_;
  std::chrono::steady_clock::time_point start_;
  int64_t calls_ = 0, images_ = 0;
  std::shared_ptr<AttentionTimer> timer_ = std::make_shared<AttentionTimer>();
};

int articulation_steps(int K, int depth, bool time_shift) {
  return time_shift ? K : std::min(K - depth, K - 1) + 1;
}

std::vector<int64_t> timesteps_for(const RsactrlModel& model, const RsactrlOptions& options) {
  return uniform_ddim_timesteps(static_cast<int64_t>(model.alphas_cumprod.size()), options.steps);
}

void check_model(const RsactrlModel& model) {
  if (model.unet == nullptr) fail(ErrorCode::kFailedPrecondition, "rsactrl: no UNet loaded");
  if (model.alphas_cumprod.empty())
    fail(ErrorCode::kFailedPrecondition, "rsactrl: no noise schedule");
}

void check_context(const RsactrlModel& model, const at::Tensor& context, const char* name) {
  const int64_t dim = model.unet->config().context_dim;
  if (!context.defined() || context.dim() != 3 || context.size(0) != 1 || context.size(2) != dim)
    invalid_argument("rsactrl: {} context must be [1, T, {}], got {}", name, dim, shape_of(context));
  if (!at::isfinite(context).all().item<bool>())
    invalid_argument("rsactrl: {} context has non-finite values", name);
}

void check_cameras(const RsactrlModel& model, const at::Tensor& cameras, int64_t views) {
  const int64_t dim = model.unet->config().camera_dim;
  if (!cameras.defined() || cameras.dim() != 2 || cameras.size(0) != views || cameras.size(1) != dim)
    invalid_argument("rsactrl: cameras must be [{}, {}], got {}", views, dim, shape_of(cameras));
  if (!at::isfinite(cameras).all().item<bool>())
    invalid_argument("rsactrl: a camera vector has non-finite values");
}

void check_latents(const at::Tensor& latents) {
  if (!latents.defined() || latents.dim() != 4 || latents.size(0) < 1)
    invalid_argument("rsactrl: latents must be [V, C, h, w], got {}", shape_of(latents));
  if (!at::isfinite(latents).all().item<bool>())
    invalid_argument("rsactrl: latents have non-finite values");
}

// [1, T, D] contexts → [n_neg + n_pos, T, D]: the reference's CFG order, unconditional first.
at::Tensor cfg_context(const at::Tensor& negative, const at::Tensor& positive, int64_t per_branch) {
  return at::cat({negative.expand({per_branch, negative.size(1), negative.size(2)}),
                  positive.expand({per_branch, positive.size(1), positive.size(2)})})
      .contiguous();
}

InversionResult invert_impl(const RsactrlModel& model, const at::Tensor& latents,
                            const at::Tensor& cameras, const at::Tensor& source_context,
                            const at::Tensor& negative_context, const RsactrlOptions& options,
                            bool need_unconditional, Tracker& tracker) {
  const int64_t V = latents.size(0);
  const std::vector<InversionStep> steps =
      inversion_steps(model.alphas_cumprod, timesteps_for(model, options), options.inversion_mode);
  const int K = static_cast<int>(steps.size());
  const bool both = options.inversion_guidance != 1.0 || need_unconditional;
  const at::Tensor context =
      both ? cfg_context(negative_context, source_context, V)
           : source_context.expand({V, source_context.size(1), source_context.size(2)}).contiguous();
  const at::Tensor camera = both ? at::cat({cameras, cameras}) : cameras;

  InversionResult result;
  at::Tensor x = latents.to(at::kFloat).contiguous();
  result.trajectory.push_back(x);
  for (int i = 0; i < K; ++i) {
    const at::Tensor input = both ? at::cat({x, x}) : x;
    const at::Tensor out = tracker.unet(model, input, steps[i].timestep, context, camera, V, nullptr);
    at::Tensor eps = out;
    std::map<std::string, double> metrics;
    if (both) {
      const at::Tensor eu = out.narrow(0, 0, V), ec = out.narrow(0, V, V);
      const at::Tensor diff = ec - eu;
      eps = eu + options.inversion_guidance * diff;
      const double norm = diff.norm().item<double>();
      result.noise_difference.push_back(std::sqrt(2.0) * norm);
      result.noise_difference_rms.push_back(norm / std::sqrt(static_cast<double>(diff.numel())));
      metrics["noise_difference"] = result.noise_difference.back();
    }
    x = inversion_update(x, eps, steps[i]);
    result.trajectory.push_back(x);
    result.eps.push_back(eps);
    tracker.step("inversion", i + 1, K, std::move(metrics));
  }
  return result;
}

ArticulationResult articulate_impl(const RsactrlModel& model, const InversionResult& inversion,
                                   const at::Tensor& cameras, const at::Tensor& target_context,
                                   const at::Tensor& negative_context,
                                   const RsactrlOptions& options, int depth,
                                   bool record_intermediates, const std::string& phase,
                                   Tracker& tracker) {
  const std::vector<SamplingStep> all_steps =
      sampling_steps(model.alphas_cumprod, timesteps_for(model, options));
  const int K = static_cast<int>(all_steps.size());
  if (static_cast<int>(inversion.trajectory.size()) != K + 1)
    invalid_argument("rsactrl: the inversion has {} latents, {} steps need {}",
                     inversion.trajectory.size(), K, K + 1);
  if (depth < 0 || depth > K) invalid_argument("rsactrl: depth {} outside [0, {}]", depth, K);
  const int inverted = K - depth;
  // Execution index i → schedule index j = K − 1 − i. Un-shifted, T[k] sits at level ā(τ_k)
  // (standard indexing), so sampling starts at j = k: the exact level-by-level reverse.
  const int first = K - articulation_steps(K, depth, options.time_shift);

  const at::Tensor start = inversion.trajectory[inverted];
  const int64_t V = start.size(0);
  const at::Tensor context = cfg_context(negative_context, target_context, 2 * V);
  const at::Tensor frame_cameras = cameras.repeat_interleave(2, 0);  // AABBCC…
  const at::Tensor camera = at::cat({frame_cameras, frame_cameras});

  ArticulationResult result;
  result.depth = depth;
  at::Tensor source = start.clone(), target = start.clone();
  if (record_intermediates) {
    result.source_x.push_back(source);
    result.target_x.push_back(target);
    result.target_pred_x0.push_back(target);
  }
  const int total = K - first;
  const double attention_before = tracker.attention_timer().seconds;
  for (int i = first; i < K; ++i) {
    const int step = i - first;
    const SamplingStep& s = all_steps[i];
    const int j = K - 1 - i;
    const at::Tensor frames = at::stack({source, target}, 1).flatten(0, 1);  // [2V, …], 2v + f
    const SelfAttentionHook hook =
        make_rsactrl_hook(options.rewire, step, options.rewire_form, tracker.timer());
    const at::Tensor out =
        tracker.unet(model, at::cat({frames, frames}), s.timestep, context, camera, 2 * V, hook);
    const at::Tensor eu = out.narrow(0, 0, 2 * V), ec = out.narrow(0, 2 * V, 2 * V);
    const at::Tensor diff = ec - eu;
    const at::Tensor eps = eu + options.guidance * diff;
    result.noise_difference.push_back(diff.norm().item<double>());

    at::Tensor pred_x0;
    const at::Tensor next = sampling_update(frames, eps, s, &pred_x0);
    const at::Tensor next_frames = next.unflatten(0, {V, 2});
    const at::Tensor pred_frames = pred_x0.unflatten(0, {V, 2});
    source = next_frames.select(1, 0).contiguous();
    target = next_frames.select(1, 1).contiguous();
    if (options.anchor_weight != 1.0)  // the authors pull after step j towards T[j + 1]
      source = options.anchor_weight * source +
               (1.0 - options.anchor_weight) * inversion.trajectory[j + 1];
    if (record_intermediates) {
      result.source_eps.push_back(eps.unflatten(0, {V, 2}).select(1, 0).contiguous());
      result.source_x.push_back(source);
      result.target_x.push_back(target);
      result.target_pred_x0.push_back(pred_frames.select(1, 1).contiguous());
    }
    if (i == K - 1) result.source_pred_x0 = pred_frames.select(1, 0).contiguous();
    const RsactrlCallbacks& cb = tracker.callbacks();
    if (options.preview_every > 0 && cb.preview && (step + 1) % options.preview_every == 0 &&
        model.vae != nullptr)
      cb.preview({step + 1, total, decode_latents(model, pred_frames.select(1, 1).contiguous())});
    tracker.step(phase, step + 1, total,
                 {{"depth", static_cast<double>(depth)}, {"noise_difference", result.noise_difference.back()}});
  }
  if (!result.source_pred_x0.defined()) result.source_pred_x0 = source;
  result.attention_s = tracker.attention_timer().seconds - attention_before;
  result.sources = source;
  result.targets = target;
  return result;
}

double mean_squared(const at::Tensor& a, const at::Tensor& b) {
  return (a - b).pow(2).mean().item<double>();
}

// The depth search of docs/rsactrl.md ("Choosing the depth") for one candidate: δ curves of the
// articulated intermediates against the source frames' final x̂0.
DepthScore score_candidate(const RsactrlModel& model, const ArticulationResult& run,
                           SearchSpace space) {
  auto view = [&](const at::Tensor& z) {
    return space == SearchSpace::kImage ? decode_latents(model, z) : z;
  };
  const at::Tensor reference = view(run.source_pred_x0);
  std::vector<double> m_pred, m_x;
  for (size_t t = 0; t < run.target_x.size(); ++t) {
    m_pred.push_back(mean_squared(view(run.target_pred_x0[t]), reference));
    m_x.push_back(mean_squared(view(run.target_x[t]), reference));
  }
  return score_depth(run.depth, m_pred, m_x);
}

}  // namespace

at::Tensor inversion_update(const at::Tensor& x, const at::Tensor& eps, const InversionStep& step) {
  const double a = step.a, b = step.b;
  return (x - std::sqrt(1.0 - a) * eps) * std::sqrt(b / a) + std::sqrt(1.0 - b) * eps;
}

at::Tensor sampling_update(const at::Tensor& x, const at::Tensor& eps, const SamplingStep& step,
                           at::Tensor* pred_x0) {
  const at::Tensor x0 = (x - std::sqrt(1.0 - step.a) * eps) / std::sqrt(step.a);
  if (pred_x0 != nullptr) *pred_x0 = x0;
  return std::sqrt(step.a_prev) * x0 + std::sqrt(1.0 - step.a_prev) * eps;
}

RsactrlModel rsactrl_model(const MvDreamModel& model) {
  RsactrlModel m;
  m.unet = &model.unet();
  try {
    m.vae = &model.vae();
  } catch (const Error&) {
    m.vae = nullptr;  // decode-less use (benchmarks of the UNet path)
  }
  const at::Tensor ac = model.schedule().alphas_cumprod.to(at::kDouble).contiguous();
  m.alphas_cumprod.assign(ac.data_ptr<double>(), ac.data_ptr<double>() + ac.numel());
  m.scale_factor = model.config().schedule.scale_factor;
  return m;
}

at::Tensor encode_views(const RsactrlModel& model, const at::Tensor& images) {
  if (model.vae == nullptr || !model.vae->has_encoder())
    fail(ErrorCode::kFailedPrecondition, "rsactrl: encoding views needs the VAE encoder");
  if (!images.defined() || images.dim() != 4 || images.size(1) != 3)
    invalid_argument("rsactrl: images must be [V, 3, H, W], got {}", shape_of(images));
  if (!at::isfinite(images).all().item<bool>())
    invalid_argument("rsactrl: images have non-finite values");
  return model.vae->encode(images.to(at::kFloat).contiguous()).mean * model.scale_factor;
}

at::Tensor decode_latents(const RsactrlModel& model, const at::Tensor& latents) {
  if (model.vae == nullptr) fail(ErrorCode::kFailedPrecondition, "rsactrl: no VAE decoder loaded");
  return model.vae->decode(latents / model.scale_factor);
}

InversionResult invert(const RsactrlModel& model, const at::Tensor& latents,
                       const at::Tensor& cameras, const at::Tensor& source_context,
                       const at::Tensor& negative_context, const RsactrlOptions& options,
                       const RsactrlCallbacks& callbacks) {
  check_model(model);
  check_latents(latents);
  options.validate(static_cast<int>(latents.size(0)));
  check_cameras(model, cameras, latents.size(0));
  check_context(model, source_context, "source");
  check_context(model, negative_context, "negative");
  Tracker tracker(callbacks, 0);
  return invert_impl(model, latents, cameras, source_context, negative_context, options,
                     options.depth_mode == DepthMode::kNoiseDifference, tracker);
}

ArticulationResult articulate(const RsactrlModel& model, const InversionResult& inversion,
                              const at::Tensor& cameras, const at::Tensor& target_context,
                              const at::Tensor& negative_context, const RsactrlOptions& options,
                              int depth, bool record_intermediates,
                              const RsactrlCallbacks& callbacks) {
  check_model(model);
  if (inversion.trajectory.empty()) invalid_argument("rsactrl: empty inversion trajectory");
  const int64_t V = inversion.trajectory.front().size(0);
  options.validate(static_cast<int>(V));
  check_cameras(model, cameras, V);
  check_context(model, target_context, "target");
  check_context(model, negative_context, "negative");
  Tracker tracker(callbacks, 0);
  return articulate_impl(model, inversion, cameras, target_context, negative_context, options,
                         depth, record_intermediates, "articulation", tracker);
}

RsactrlResult generate(const RsactrlModel& model, const RsactrlInputs& inputs,
                       const RsactrlOptions& options, const RsactrlCallbacks& callbacks) {
  check_model(model);
  const auto t0 = std::chrono::steady_clock::now();
  RsactrlResult result;
  RsactrlDiagnostics& diag = result.diagnostics;
  diag.depth_mode = options.depth_mode;

  // Everything cheap is checked before the encoder runs.
  const at::Tensor& given = inputs.latents.defined() ? inputs.latents : inputs.images;
  if (!given.defined() || given.dim() != 4)
    invalid_argument("rsactrl: images must be [V, 3, H, W] (or latents [V, C, h, w]), got {}",
                     shape_of(given));
  const int64_t V = given.size(0);
  options.validate(static_cast<int>(V));
  check_cameras(model, inputs.cameras, V);
  check_context(model, inputs.source_context, "source");
  check_context(model, inputs.target_context, "target");
  check_context(model, inputs.negative_context, "negative");
  const int K = static_cast<int>(timesteps_for(model, options).size());
  if (options.depth_mode == DepthMode::kFixed && (options.depth < 0 || options.depth > K))
    invalid_argument("rsactrl: depth {} outside [0, {}]", options.depth, K);
  for (int d : options.search_depths)
    if (options.depth_mode == DepthMode::kSearch && (d < 0 || d > K))
      invalid_argument("rsactrl: search depth {} outside [0, {}]", d, K);
  const at::Tensor cameras = inputs.cameras.to(at::kFloat).contiguous();

  const at::Tensor latents =
      inputs.latents.defined() ? inputs.latents.to(at::kFloat) : encode_views(model, inputs.images);
  diag.encode_s = seconds_since(t0);
  check_latents(latents);

  const bool need_uncond = options.depth_mode == DepthMode::kNoiseDifference;
  const bool both = options.inversion_guidance != 1.0 || need_uncond;
  // Planned work for the ETA; the articulation's length depends on the depth when not shifted.
  const int64_t inversion_images = int64_t{K} * (both ? 2 : 1) * V;
  const int64_t step_images = 4 * V;
  int64_t planned =
      inversion_images + articulation_steps(K, options.depth, options.time_shift) * step_images;
  if (options.depth_mode == DepthMode::kSearch)
    planned += static_cast<int64_t>(options.search_depths.size()) * K * step_images;
  Tracker tracker(callbacks, planned);

  auto phase_start = std::chrono::steady_clock::now();
  InversionResult inversion = invert_impl(model, latents, cameras, inputs.source_context,
                                          inputs.negative_context, options, need_uncond, tracker);
  diag.inversion_s = seconds_since(phase_start);
  diag.inversion_noise_difference = inversion.noise_difference;
  diag.inversion_noise_difference_rms = inversion.noise_difference_rms;

  int depth = options.depth;
  if (options.depth_mode == DepthMode::kNoiseDifference) {
    diag.noise_rule = choose_depth(inversion.noise_difference_rms, options.depth_rule);
    depth = diag.noise_rule.depth;
  } else if (options.depth_mode == DepthMode::kSearch) {
    phase_start = std::chrono::steady_clock::now();
    for (int d : options.search_depths) {
      const ArticulationResult run =
          articulate_impl(model, inversion, cameras, inputs.target_context,
                          inputs.negative_context, options, d, true, "depth-search", tracker);
      diag.search_scores.push_back(score_candidate(model, run, options.search_space));
      spdlog::info("rsactrl depth search: d = {} score {:.5f}", d, diag.search_scores.back().score);
    }
    depth = pick_searched_depth(diag.search_scores);
    diag.search_s = seconds_since(phase_start);
  }
  if (!options.time_shift && options.depth_mode != DepthMode::kFixed)
    tracker.plan_more(int64_t{articulation_steps(K, depth, false) -
                              articulation_steps(K, options.depth, false)} * step_images);
  diag.depth = depth;
  spdlog::info("rsactrl: depth {} ({}), {} views, {} steps", depth, to_string(options.depth_mode), V, K);

  phase_start = std::chrono::steady_clock::now();
  ArticulationResult art = articulate_impl(model, inversion, cameras, inputs.target_context,
                                           inputs.negative_context, options, depth, false,
                                           "articulation", tracker);
  diag.articulation_s = seconds_since(phase_start);
  diag.attention_s = art.attention_s;
  diag.articulation_noise_difference = art.noise_difference;
  diag.unet_calls = tracker.calls();
  diag.unet_images = tracker.images();

  result.target_latents = art.targets;
  result.source_latents = art.sources;
  if (model.vae != nullptr) {
    callbacks.cancel.throw_if_cancelled("rsactrl generation");
    phase_start = std::chrono::steady_clock::now();
    const at::Tensor decoded = decode_latents(model, at::cat({art.targets, art.sources}));
    result.targets = decoded.narrow(0, 0, V);
    result.sources = decoded.narrow(0, V, V);
    diag.decode_s = seconds_since(phase_start);
  }
  spdlog::info("rsactrl: done in {:.1f} s ({} UNet calls, {} images)", seconds_since(t0),
               diag.unet_calls, diag.unet_images);
  return result;
}

}  // namespace a3d::diffusion
