#include "pipeline/text_mode.h"

#include <algorithm>
#include <cctype>
#include <set>

#include <spdlog/spdlog.h>

#include "asset/gltf_save.h"
#include "asset/pose.h"
#include "diffusion/model.h"
#include "keypoints/features_torch.h"
#include "pipeline/job.h"

namespace a3d::pipeline {

// The source side of one asset under one set of options: everything a target prompt reuses.
struct PreparedSource {
  std::string source_prompt;
  std::vector<render::Camera> cameras;
  render::Framing framing;
  std::vector<render::ViewImages> renders;
  std::vector<keypoints::SourceView> source_views;
  keypoints::SourceGeometry geometry;
  // The renders' feature maps or SuperAnimal detections for the job's keypoint method (null for the
  // classical matcher): computed once here, reused by every target prompt.
  std::shared_ptr<const keypoints::SourceKeypoints> source_keypoints;
  at::Tensor camera_vectors;  // [V, 16]
  at::Tensor latents;         // [V, 4, h, w]
  at::Tensor source_context, negative_context;
  // Empty for DepthMode::kSearch, whose inversion runs inside rsactrl::generate.
  diffusion::InversionResult inversion;
  diffusion::DepthChoice noise_rule;  // DepthMode::kNoiseDifference
  int64_t inversion_unet_calls = 0, inversion_unet_images = 0;
};

namespace {

using namespace detail;

size_t tensor_bytes(const at::Tensor& t) { return t.defined() ? t.numel() * t.element_size() : 0; }
size_t mat_bytes(const cv::Mat& m) { return m.empty() ? 0 : m.total() * m.elemSize(); }

size_t count_bytes(const PreparedSource& s) {
  size_t n = tensor_bytes(s.camera_vectors) + tensor_bytes(s.latents) + tensor_bytes(s.source_context) +
             tensor_bytes(s.negative_context);
  for (const auto& t : s.inversion.trajectory) n += tensor_bytes(t);
  for (const auto& t : s.inversion.eps) n += tensor_bytes(t);
  for (const auto& r : s.renders)
    n += mat_bytes(r.color) + mat_bytes(r.depth) + mat_bytes(r.mask) + mat_bytes(r.triangle) + mat_bytes(r.barycentric);
  for (const auto& v : s.source_views)
    n += mat_bytes(v.colour) + mat_bytes(v.mask) + mat_bytes(v.triangle_ids) + mat_bytes(v.barycentrics);
  n += s.geometry.vertices.size() * sizeof(Eigen::Vector3f) + s.geometry.indices.size() * sizeof(uint32_t) +
       s.geometry.texcoords.size() * sizeof(Eigen::Vector2f) + s.geometry.triangle_texture.size() * sizeof(int);
  if (s.source_keypoints) {
    for (const auto& map : s.source_keypoints->features) n += map.data.size() * sizeof(float);
    n += s.source_keypoints->superanimal.size() * sizeof(keypoints::KeypointSet);
  }
  return n;
}

// FNV-1a over the bytes that decide what the renders look like: the source file's hash (when it
// came from a file) and the geometry, skin and rest pose (the sample asset has no file).
class Fingerprint {
 public:
  void bytes(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h_ = (h_ ^ p[i]) * 1099511628211ull;
  }
  template <typename T>
  void vector(const std::vector<T>& v) {
    const uint64_t n = v.size();
    bytes(&n, sizeof n);
    if (!v.empty()) bytes(v.data(), v.size() * sizeof(T));
  }
  void text(const std::string& s) { vector(std::vector<char>(s.begin(), s.end())); }
  template <typename T>
  void value(const T& v) { bytes(&v, sizeof v); }
  uint64_t digest() const { return h_; }

 private:
  uint64_t h_ = 1469598103934665603ull;
};

// Whether a prepared source keeps the renders' keypoint data, and for which method: features and
// SuperAnimal do (a network pass over the renders), the classical matcher does not.
keypoints::Method cached_keypoint_method(const ArticulateOptions& o, const keypoints::KeypointModels& models) {
  try {
    return keypoints::choose_method(o.keypoints, models).method;
  } catch (const Error&) {
    return keypoints::Method::kClassical;  // e.g. `features` without an extractor: the keypoint stage says so
  }
}

std::string cache_key(const diffusion::MvDreamModel& model, const asset::Asset& asset,
                      const ArticulateOptions& o, const TextModeOptions& t, const std::string& source_prompt,
                      const keypoints::KeypointModels& keypoint_models) {
  Fingerprint f;
  // The keypoint method and the network an entry's source keypoints come from.
  const keypoints::Method method = cached_keypoint_method(o, keypoint_models);
  f.value(method);
  if (method == keypoints::Method::kFeatures) {
    f.value(reinterpret_cast<uintptr_t>(keypoint_models.features.get()));
    f.text(keypoint_models.features->describe());
  }
  if (method == keypoints::Method::kSuperAnimal) {
    f.value(reinterpret_cast<uintptr_t>(keypoint_models.superanimal.get()));
    f.text(keypoint_models.superanimal->path());
  }
  f.text(asset.content_hash);
  f.vector(asset.mesh.positions);
  f.vector(asset.mesh.indices);
  f.vector(asset.mesh.joints);
  f.vector(asset.mesh.weights);
  f.vector(asset.mesh.uv0);
  f.vector(asset.mesh.colors);
  for (const auto& node : asset.tree.nodes) {
    f.value(node.rest.translation);
    f.value(node.rest.rotation.coeffs());
    f.value(node.rest.scale);
  }
  for (const auto& tex : asset.textures) f.vector(tex.rgba);
  for (const auto& m : asset.materials) f.value(m.base_color_factor);
  f.value(o.views);
  f.value(o.image_size);
  f.value(o.render.background);
  f.value(o.render.lighting);
  f.value(o.render.ambient);
  f.text(source_prompt + t.prompt_suffix);
  f.text(t.negative_prompt);
  const diffusion::RsactrlOptions& r = t.rsactrl;
  f.value(r.steps);
  f.value(r.inversion_guidance);
  f.value(r.inversion_mode);
  // The unconditional branch is recorded only when a depth rule needs it; search inverts inside generate.
  f.value(r.depth_mode);
  // The model: one object per loaded directory; its address and architecture tell models apart
  // within a process (a reloaded model gets a fresh cache from its owner).
  f.value(reinterpret_cast<uintptr_t>(&model.unet()));
  f.value(model.config().unet.model_channels);
  f.value(model.config().unet.context_dim);
  return fmt::format("{}:{:016x}", asset.content_hash.empty() ? asset.name : asset.content_hash.substr(0, 16),
                     f.digest());
}

int model_image_size(const diffusion::MvDreamModel& model) {
  return static_cast<int>(model.config().unet.image_size * model.vae().downsample_factor());
}

// Renders (RGBA8, background composited) → [V, 3, H, W] in [−1, 1].
at::Tensor to_model_images(const std::vector<render::ViewImages>& renders) {
  std::vector<at::Tensor> views;
  for (const auto& r : renders) {
    const cv::Mat& c = r.color;
    at::Tensor t = at::from_blob(c.data, {c.rows, c.cols, c.channels()}, at::kByte).clone();
    views.push_back((t.narrow(2, 0, 3).to(at::kFloat) / 127.5 - 1.0).permute({2, 0, 1}));
  }
  return at::stack(views).contiguous();
}

std::vector<keypoints::TargetView> to_target_views(const at::Tensor& images) {
  const at::Tensor u8 = diffusion::to_uint8_nhwc(images).contiguous();
  std::vector<keypoints::TargetView> targets;
  for (int64_t v = 0; v < u8.size(0); ++v) {
    const at::Tensor img = u8[v].contiguous();
    cv::Mat rgb(static_cast<int>(img.size(0)), static_cast<int>(img.size(1)), CV_8UC3, img.data_ptr<uint8_t>());
    targets.push_back({rgb.clone(), cv::Mat()});
  }
  return targets;
}

at::Tensor camera_vectors(const std::vector<render::Camera>& cameras) {
  std::vector<at::Tensor> rows;
  for (const auto& c : cameras) rows.push_back(at::tensor(std::vector<float>(c.conditioning.begin(), c.conditioning.end())));
  return at::stack(rows);
}

int inversion_steps_of(const TextModeOptions& t) { return t.rsactrl.steps; }

int articulation_steps_of(const TextModeOptions& t) {
  const auto& r = t.rsactrl;
  return r.time_shift ? r.steps : std::min(r.steps - r.depth, r.steps - 1) + 1;
}

// Planned work in UNet-image equivalents (the unit that dominates at full size). Encode, decode and
// the tail are given their measured share relative to one UNet image (benchmarks/pipeline).
struct Weights {
  double render, encode, inversion, articulation, decode, tail;
};

Weights plan_weights(const TextModeOptions& t, int views) {
  const auto& r = t.rsactrl;
  const bool both = r.inversion_guidance != 1.0 || r.depth_mode == diffusion::DepthMode::kNoiseDifference;
  Weights w;
  w.render = 0.05 * views;
  w.encode = 0.5 * views + 1.0;  // the VAE encoder per view, plus the text tower
  w.inversion = static_cast<double>(inversion_steps_of(t)) * (both ? 2 : 1) * views;
  w.articulation = static_cast<double>(articulation_steps_of(t)) * 4 * views;
  if (r.depth_mode == diffusion::DepthMode::kSearch)
    w.articulation += static_cast<double>(r.search_depths.size()) * r.steps * 4 * views;
  w.decode = 1.0 * 2 * views;
  w.tail = 1.5 * views;
  return w;
}

struct PromptStages {
  size_t articulation, decode;
  TailStages tail;
};

PromptStages add_prompt_stages(JobPlan& plan, const Weights& w) {
  PromptStages s;
  s.articulation = plan.add("articulation", w.articulation);
  s.decode = plan.add("decode", w.decode);
  s.tail = add_tail(plan, w.tail);
  return s;
}

struct SourceStages {
  size_t render, encode, inversion;
};

SourceStages add_source_stages(JobPlan& plan, const Weights& w) {
  return {plan.add("render", w.render), plan.add("encode", w.encode), plan.add("inversion", w.inversion)};
}

// UNet work as rsactrl's own events count it (per call of invert / articulate).
struct UnetCount {
  int64_t calls = 0, images = 0;
};

// rsactrl's events (phase, step/total) mapped onto one stage of the job plan; `count` keeps the
// UNet work they report.
ProgressFn stage_progress(const JobPlan& plan, size_t index, UnetCount* count) {
  return [&plan, index, count](const ProgressEvent& e) {
    if (auto it = e.metrics.find("unet_evals"); it != e.metrics.end()) count->calls = static_cast<int64_t>(it->second);
    if (auto it = e.metrics.find("unet_images"); it != e.metrics.end()) count->images = static_cast<int64_t>(it->second);
    const double f = e.total > 0 ? static_cast<double>(e.step) / e.total : 0.0;
    plan.report(index, f, fmt::format("{} step {}/{}", e.phase, e.step, e.total), e);
  };
}

void validate_text(const diffusion::MvDreamModel& model, const asset::Asset& asset, const ArticulateOptions& o,
                   const TextModeOptions& t) {
  validate_job(asset, o);
  const int size = model_image_size(model);
  if (o.image_size != size)
    invalid_argument("image size {} does not match the model's {} (set ArticulateOptions::image_size)",
                     o.image_size, size);
  t.rsactrl.validate(o.views);
  if (t.rsactrl.depth_mode == diffusion::DepthMode::kFixed &&
      (t.rsactrl.depth < 0 || t.rsactrl.depth > t.rsactrl.steps))
    invalid_argument("rsactrl: depth {} outside [0, {}]", t.rsactrl.depth, t.rsactrl.steps);
}

std::string checked_prompt(const std::string& prompt, const char* what) {
  const bool blank = std::all_of(prompt.begin(), prompt.end(), [](unsigned char c) { return std::isspace(c); });
  if (blank) invalid_argument("the {} is empty", what);
  return prompt;
}

// Render → encode → inversion, or the cached result of exactly that.
std::shared_ptr<const PreparedSource> prepare_source(render::Renderer& renderer,
                                                     const diffusion::MvDreamModel& model,
                                                     const diffusion::RsactrlModel& rsactrl,
                                                     const asset::Asset& asset, const ArticulateOptions& o,
                                                     const TextModeOptions& t, const std::string& source_prompt,
                                                     ArticulationCache* cache, const CancellationToken& cancel,
                                                     const keypoints::KeypointModels& keypoint_models,
                                                     const JobPlan& plan, const SourceStages& stages,
                                                     std::vector<StageTiming>& timings, bool* hit) {
  const std::string key = cache_key(model, asset, o, t, source_prompt, keypoint_models);
  if (cache) {
    if (auto found = cache->find(key)) {
      *hit = true;
      spdlog::info("articulate: source side of '{}' from the cache ({})", asset.name, key);
      plan.report(stages.inversion, 1, "source renders, latents and inversion reused");
      return found;
    }
  }
  *hit = false;
  auto s = std::make_shared<PreparedSource>();
  s->source_prompt = source_prompt;
  s->cameras = job_cameras(o);
  s->framing = job_framing(asset);
  const asset::Pose rest = asset::rest_pose(asset.tree);

  plan.report(stages.render, 0, fmt::format("rendering {} views of '{}'", o.views, asset.name));
  s->renders = run_stage("render", timings, [&] {
    return renderer.render(asset, rest, s->framing, s->cameras, o.render);
  });
  s->source_views = keypoints::source_views(s->renders, s->cameras);
  s->geometry = keypoints::source_geometry(asset, rest, s->framing);
  cancel.throw_if_cancelled("articulate");

  plan.report(stages.encode, 0, "encoding the source views and prompts");
  run_stage("encode", timings, [&] {
    s->camera_vectors = camera_vectors(s->cameras);
    const at::Tensor contexts = model.encode_prompts({source_prompt + t.prompt_suffix, t.negative_prompt});
    s->source_context = contexts.narrow(0, 0, 1).contiguous();
    s->negative_context = contexts.narrow(0, 1, 1).contiguous();
    s->latents = diffusion::encode_views(rsactrl, to_model_images(s->renders));
  });
  cancel.throw_if_cancelled("articulate");
  if (cached_keypoint_method(o, keypoint_models) != keypoints::Method::kClassical) {
    s->source_keypoints = run_stage("source keypoints", timings, [&] {
      return std::make_shared<const keypoints::SourceKeypoints>(
          keypoints::source_keypoints(s->source_views, o.keypoints, keypoint_models));
    });
    cancel.throw_if_cancelled("articulate");
  }

  if (t.rsactrl.depth_mode != diffusion::DepthMode::kSearch) {
    plan.report(stages.inversion, 0, fmt::format("inverting with \"{}\"", source_prompt));
    diffusion::RsactrlCallbacks callbacks;
    callbacks.cancel = cancel;
    UnetCount count;
    callbacks.progress = stage_progress(plan, stages.inversion, &count);
    s->inversion = run_stage("inversion", timings, [&] {
      return diffusion::invert(rsactrl, s->latents, s->camera_vectors, s->source_context, s->negative_context,
                               t.rsactrl, callbacks);
    });
    s->inversion_unet_calls = count.calls;
    s->inversion_unet_images = count.images;
    if (t.rsactrl.depth_mode == diffusion::DepthMode::kNoiseDifference)
      s->noise_rule = diffusion::choose_depth(s->inversion.noise_difference_rms, t.rsactrl.depth_rule);
  }
  if (cache) cache->insert(key, s, count_bytes(*s));
  return s;
}

void generate_and_pose(render::Renderer& renderer, const diffusion::MvDreamModel& model,
                       const diffusion::RsactrlModel& rsactrl, const asset::Asset& asset, const PreparedSource& source,
                       const std::string& target_prompt, const ArticulateOptions& o, const TextModeOptions& t,
                       const keypoints::KeypointModels& keypoint_models, const CancellationToken& cancel,
                       const JobPlan& plan, const PromptStages& stages, TextArticulateResult& result);

// One prompt against a prepared source: articulation → decode → keypoints → solve → save. Failures
// after the source side are JobFailures carrying this prompt's partial result.
TextArticulateResult articulate_prepared(render::Renderer& renderer, const diffusion::MvDreamModel& model,
                                         const diffusion::RsactrlModel& rsactrl, const asset::Asset& asset,
                                         const PreparedSource& source, const std::string& target_prompt,
                                         const ArticulateOptions& o, const TextModeOptions& t,
                                         const keypoints::KeypointModels& keypoint_models,
                                         const CancellationToken& cancel, const JobPlan& plan,
                                         const PromptStages& stages, TextArticulateResult result) {
  ArticulateResult& job = result.job;
  TextModeMetrics& m = result.text;
  job.cameras = source.cameras;
  job.framing = source.framing;
  job.source_renders = source.renders;
  m.target_prompt = target_prompt;
  m.source_prompt = source.source_prompt;
  m.depth_mode = t.rsactrl.depth_mode;
  m.inversion_noise_difference_rms = source.inversion.noise_difference_rms;

  try {
    generate_and_pose(renderer, model, rsactrl, asset, source, target_prompt, o, t, keypoint_models, cancel, plan,
                      stages, result);
  } catch (const Error& e) {
    spdlog::warn("articulate: \"{}\" failed: {}", target_prompt, e.what());
    throw JobFailure(e, std::make_shared<ArticulateResult>(std::move(job)));
  }
  return result;
}

void generate_and_pose(render::Renderer& renderer, const diffusion::MvDreamModel& model,
                       const diffusion::RsactrlModel& rsactrl, const asset::Asset& asset, const PreparedSource& source,
                       const std::string& target_prompt, const ArticulateOptions& o, const TextModeOptions& t,
                       const keypoints::KeypointModels& keypoint_models, const CancellationToken& cancel,
                       const JobPlan& plan, const PromptStages& stages, TextArticulateResult& result) {
  ArticulateResult& job = result.job;
  TextModeMetrics& m = result.text;
  plan.report(stages.articulation, 0, fmt::format("articulating \"{}\"", target_prompt));
  diffusion::RsactrlCallbacks callbacks;
  callbacks.cancel = cancel;
  UnetCount count;
  callbacks.progress = stage_progress(plan, stages.articulation, &count);
  at::Tensor target_latents, target_images;
  if (t.rsactrl.depth_mode == diffusion::DepthMode::kSearch) {
    // The search scores candidates inside generate (its inversion included), from the cached latents.
    const diffusion::RsactrlResult generated = run_stage("articulation", job.timings, [&] {
      diffusion::RsactrlInputs inputs;
      inputs.latents = source.latents;
      inputs.cameras = source.camera_vectors;
      inputs.source_context = source.source_context;
      inputs.negative_context = source.negative_context;
      inputs.target_context = model.encode_prompts({target_prompt + t.prompt_suffix});
      return diffusion::generate(rsactrl, inputs, t.rsactrl, callbacks);
    });
    m.inversion_ran = true;
    m.depth = generated.diagnostics.depth;
    m.unet_calls += generated.diagnostics.unet_calls;
    m.unet_images += generated.diagnostics.unet_images;
    m.inversion_noise_difference_rms = generated.diagnostics.inversion_noise_difference_rms;
    target_images = generated.targets;
    job.timings.push_back({"decode", generated.diagnostics.decode_s});
  } else {
    m.depth = t.rsactrl.depth_mode == diffusion::DepthMode::kNoiseDifference ? source.noise_rule.depth
                                                                             : t.rsactrl.depth;
    const diffusion::ArticulationResult art = run_stage("articulation", job.timings, [&] {
      const at::Tensor target_context = model.encode_prompts({target_prompt + t.prompt_suffix});
      return diffusion::articulate(rsactrl, source.inversion, source.camera_vectors, target_context,
                                   source.negative_context, t.rsactrl, m.depth, false, callbacks);
    });
    m.unet_calls += count.calls;
    m.unet_images += count.images;
    cancel.throw_if_cancelled("articulate");
    plan.report(stages.decode, 0, "decoding the posed views");
    target_images = run_stage("decode", job.timings, [&] { return diffusion::decode_latents(rsactrl, art.targets); });
  }
  cancel.throw_if_cancelled("articulate");
  spdlog::info("articulate: \"{}\" generated at depth {} ({})", target_prompt, m.depth,
               diffusion::to_string(m.depth_mode));

  const std::vector<keypoints::TargetView> targets = to_target_views(target_images);
  ArticulateOptions with_source_keypoints = o;
  with_source_keypoints.keypoints.source = source.source_keypoints;
  pose_to_targets(renderer, asset, source.source_views, source.geometry, targets, with_source_keypoints,
                  keypoint_models, cancel, plan, stages.tail, job);
}

void add_timings(std::vector<StageTiming>& into, const std::vector<StageTiming>& from) {
  for (const auto& t : from) {
    auto it = std::find_if(into.begin(), into.end(), [&](const StageTiming& s) { return s.stage == t.stage; });
    if (it == into.end()) into.push_back(t);
    else it->seconds += t.seconds;
  }
}

}  // namespace

std::shared_ptr<const keypoints::FeatureExtractor> resident_feature_extractor(const diffusion::MvDreamModel& model) {
  keypoints::DiffusionFeatureOptions o;
  o.input_size = model_image_size(model);
  o.grid = std::max(8, o.input_size / 4);
  // DIFT's tap (docs/keypoints.md, "Dense features"): the output of output_blocks[5]; a smaller
  // config with fewer decoder blocks reads its last one. decoder_features stops the pass there.
  constexpr int kDiftBlock = 5;
  o.output_blocks = {std::min(kDiftBlock, model.unet().num_output_blocks() - 1)};
  o.random_weights = model.config().random_weights;
  return std::make_shared<keypoints::DiffusionFeatureExtractor>(model.unet(), model.vae(), model.config().schedule,
                                                                model.encode_prompts({""}), o);
}

std::string default_source_prompt(const asset::Asset& asset) {
  static const std::set<std::string> kNoise = {"rig", "rigged", "model", "mesh", "glb", "gltf", "asset", "sample",
                                               "animated", "anim", "lowpoly", "low", "poly", "final", "v"};
  std::vector<std::string> words;
  std::string word;
  auto flush = [&] {
    if (!word.empty() && !kNoise.count(word)) words.push_back(word);
    word.clear();
  };
  for (size_t i = 0; i < asset.name.size(); ++i) {
    const unsigned char c = asset.name[i];
    // CamelCase splits into words ("ShibaInu" → "shiba inu").
    if (std::isupper(c) && i > 0 && std::islower(static_cast<unsigned char>(asset.name[i - 1]))) flush();
    if (std::isalpha(c)) word += static_cast<char>(std::tolower(c));
    else flush();
  }
  flush();
  if (words.empty()) return "an animal";
  std::string noun;
  for (const auto& w : words) noun += (noun.empty() ? "" : " ") + w;
  const bool vowel = std::string("aeiou").find(noun[0]) != std::string::npos;
  return (vowel ? "an " : "a ") + noun;
}

TextArticulateResult articulate_prompt(render::Renderer& renderer, const diffusion::MvDreamModel& model,
                                       const asset::Asset& asset, const std::string& target_prompt,
                                       const ArticulateOptions& options, const TextModeOptions& text_options,
                                       ArticulationCache* cache, const keypoints::KeypointModels& keypoint_models,
                                       const CancellationToken& cancel, const ProgressFn& progress) {
  MultiPromptResult multi = articulate_prompts(renderer, model, asset, {target_prompt}, options, text_options,
                                               cache, keypoint_models, cancel, progress);
  return std::move(multi.prompts.front());
}

MultiPromptResult articulate_prompts(render::Renderer& renderer, const diffusion::MvDreamModel& model,
                                     const asset::Asset& asset, const std::vector<std::string>& target_prompts,
                                     const ArticulateOptions& options, const TextModeOptions& text_options,
                                     ArticulationCache* cache, const keypoints::KeypointModels& keypoint_models,
                                     const CancellationToken& cancel, const ProgressFn& progress) {
  if (target_prompts.empty()) invalid_argument("no target prompt given");
  for (const auto& p : target_prompts) checked_prompt(p, "target prompt");
  validate_text(model, asset, options, text_options);
  const std::string source_prompt =
      text_options.source_prompt.empty() ? default_source_prompt(asset) : checked_prompt(text_options.source_prompt, "source prompt");
  const diffusion::RsactrlModel rsactrl = diffusion::rsactrl_model(model);

  // A private cache when the caller gives none: the prompts of this call still share one inversion.
  ArticulationCache local({1, ~size_t{0}});
  ArticulationCache* used = cache ? cache : &local;

  const Weights weights = plan_weights(text_options, options.views);
  JobPlan plan(progress);
  const SourceStages source_stages = add_source_stages(plan, weights);
  std::vector<PromptStages> prompt_stages;
  for (size_t i = 0; i < target_prompts.size(); ++i) prompt_stages.push_back(add_prompt_stages(plan, weights));

  MultiPromptResult out;
  std::vector<StageTiming> source_timings;
  bool hit = false;
  const auto source = prepare_source(renderer, model, rsactrl, asset, options, text_options, source_prompt, used,
                                     cancel, keypoint_models, plan, source_stages, source_timings, &hit);
  std::vector<asset::Pose> poses;
  for (size_t i = 0; i < target_prompts.size(); ++i) {
    TextArticulateResult seed;
    // The first prompt carries the source side's cost; later ones only their own.
    if (i == 0) {
      seed.job.timings = source_timings;
      seed.text.cache_hit = hit;
      seed.text.inversion_ran = !hit && text_options.rsactrl.depth_mode != diffusion::DepthMode::kSearch;
      if (seed.text.inversion_ran) {
        seed.text.unet_calls = source->inversion_unet_calls;
        seed.text.unet_images = source->inversion_unet_images;
      }
    } else {
      seed.text.cache_hit = true;
    }
    TextArticulateResult r = articulate_prepared(renderer, model, rsactrl, asset, *source, target_prompts[i], options,
                                                 text_options, keypoint_models, cancel, plan, prompt_stages[i],
                                                 std::move(seed));
    if (cache) r.text.cache = cache->stats();
    add_timings(out.timings, r.job.timings);
    poses.push_back(r.job.pose);
    out.prompts.push_back(std::move(r));
  }
  out.glb = target_prompts.size() == 1 ? out.prompts.front().job.glb
                                       : asset::save_posed_glb(asset, poses, options.save);
  return out;
}

}  // namespace a3d::pipeline
