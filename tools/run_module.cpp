#include "run_module.h"

#include <algorithm>
#include <fstream>
#include <map>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/progress.h"
#include "diffusion/model.h"
#include "diffusion/safetensors.h"

namespace a3d::tools {

using namespace a3d::diffusion;

namespace {

class Inputs {
 public:
  explicit Inputs(const std::string& path) : file_(SafetensorsFile::open(path)) {}
  bool has(const std::string& name) const { return file_.contains(name); }
  at::Tensor get(const std::string& name) const {
    if (!file_.contains(name)) invalid_argument("{}: missing input tensor '{}'", file_.path(), name);
    return file_.tensor(name);
  }
  std::optional<at::Tensor> optional(const std::string& name) const {
    if (!has(name)) return std::nullopt;
    return get(name);
  }
  int64_t num_frames() const {
    if (!has("num_frames")) return 1;
    const at::Tensor t = get("num_frames");
    if (t.numel() != 1 || at::isFloatingType(t.scalar_type()))
      invalid_argument("{}: num_frames must be one integer", file_.path());
    return t.to(at::kLong).item<int64_t>();
  }

 private:
  SafetensorsFile file_;
};

at::Tensor ids_tensor(const std::vector<std::vector<int64_t>>& rows, int64_t length) {
  at::Tensor ids = at::zeros({static_cast<int64_t>(rows.size()), length}, at::kLong);
  for (size_t i = 0; i < rows.size(); ++i)
    std::copy(rows[i].begin(), rows[i].end(), ids[static_cast<int64_t>(i)].data_ptr<int64_t>());
  return ids;
}

template <typename T>
at::Tensor vector_tensor(const std::vector<T>& v, at::ScalarType type) {
  return at::tensor(v, at::TensorOptions().dtype(type));
}

std::vector<std::string> read_prompts(const std::string& path) {
  std::ifstream in(path);
  if (!in) not_found("{}: cannot open prompts file", path);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    invalid_argument("{}: not valid JSON: {}", path, e.what());
  }
  std::vector<std::string> prompts;
  try {
    if (j.contains("prompts")) {
      prompts = j.at("prompts").get<std::vector<std::string>>();
    } else if (j.contains("rows")) {
      for (const auto& row : j.at("rows")) prompts.push_back(row.at("prompt").get<std::string>());
    } else {
      invalid_argument("{}: expected a 'prompts' list (or 'rows' with 'prompt' fields)", path);
    }
  } catch (const nlohmann::json::exception& e) {
    invalid_argument("{}: prompts must be strings: {}", path, e.what());
  }
  if (prompts.empty()) invalid_argument("{}: no prompts", path);
  return prompts;
}

ModelParts only(bool unet, bool encoder, bool decoder, bool text, bool tokenizer, Precision precision) {
  ModelParts p;
  p.precision = precision;
  p.unet = unet;
  p.vae_encoder = encoder;
  p.vae_decoder = decoder;
  p.text = text;
  p.tokenizer = tokenizer;
  return p;
}

// The branch context from `<branch>_context`, or encoded from `<branch>_tokens` (one row is
// repeated over the batch, as the reference repeats the prompt's embedding per view).
at::Tensor branch_context(const Inputs& in, const MvDreamModel& model, const std::string& branch, int64_t n) {
  at::Tensor ctx;
  if (in.has(branch + "_context")) {
    ctx = in.get(branch + "_context");
  } else if (in.has(branch + "_tokens")) {
    ctx = model.text().encode(in.get(branch + "_tokens"));
  } else {
    invalid_argument("missing input tensor '{}_context' (or '{}_tokens')", branch, branch);
  }
  if (ctx.dim() == 3 && ctx.size(0) == 1 && n > 1) ctx = ctx.expand({n, ctx.size(1), ctx.size(2)}).contiguous();
  return ctx;
}

bool needs_text(const Inputs& in, const std::vector<std::string>& branches) {
  for (const auto& b : branches)
    if (!in.has(b + "_context") && in.has(b + "_tokens")) return true;
  return false;
}

void log_progress(const ProgressEvent& e) {
  spdlog::info("{} {}: step {}/{} (t = {}) {:.1f} s, ETA {:.0f} s", e.stage, e.phase, e.step, e.total,
               e.metrics.count("timestep") ? e.metrics.at("timestep") : -1.0, e.elapsed_s, e.eta_s);
}

}  // namespace

const std::vector<std::string>& run_module_names() {
  static const std::vector<std::string> names = {"unet",     "vae-encode",  "vae-decode", "text-encode",
                                                 "tokenize", "ddim-sample", "ddim-invert"};
  return names;
}

void run_module(const RunModuleRequest& r) {
  const auto& names = run_module_names();
  if (std::find(names.begin(), names.end(), r.module) == names.end())
    invalid_argument("unknown module '{}' (expected one of unet, vae-encode, vae-decode, text-encode, tokenize, "
                     "ddim-sample, ddim-invert)", r.module);
  NamedTensors out;
  std::map<std::string, std::string> metadata = {{"module", r.module}, {"model", r.model_dir}};
  StageClock clock("run-module");

  if (r.module == "tokenize") {
    const MvDreamModel model = MvDreamModel::load(r.model_dir, only(false, false, false, false, true, r.precision));
    const auto prompts = read_prompts(r.inputs);
    const int64_t length = model.config().text.context_length;
    out.emplace_back("ids", ids_tensor(model.tokenizer().tokenize(prompts, static_cast<int>(length)), length));
  } else {
    const Inputs in(r.inputs);
    metadata["inputs"] = r.inputs;
    if (r.module == "unet") {
      const MvDreamModel model = MvDreamModel::load(r.model_dir, only(true, false, false, false, false, r.precision));
      // Fetched in order so a missing tensor is reported deterministically.
      const at::Tensor x = in.get("x");
      const at::Tensor timesteps = in.get("timesteps");
      const at::Tensor context = in.get("context");
      out.emplace_back("eps", model.unet().forward(x, timesteps, context, in.optional("camera"), in.num_frames()));
    } else if (r.module == "vae-encode") {
      const MvDreamModel model = MvDreamModel::load(r.model_dir, only(false, true, false, false, false, r.precision));
      const VaePosterior p = model.vae().encode(in.get("image"));
      out = {{"moments", p.moments}, {"mean", p.mean}, {"logvar", p.logvar}, {"std", p.std},
             {"latent_scaled", p.mean * model.config().schedule.scale_factor}};
    } else if (r.module == "vae-decode") {
      const MvDreamModel model = MvDreamModel::load(r.model_dir, only(false, false, true, false, false, r.precision));
      const at::Tensor image = in.has("z") ? model.decode_latents(in.get("z")) : model.vae().decode(in.get("z_unscaled"));
      out = {{"image", image}, {"image_u8", to_uint8_nhwc(image)}};
    } else if (r.module == "text-encode") {
      const MvDreamModel model = MvDreamModel::load(r.model_dir, only(false, false, false, true, false, r.precision));
      out.emplace_back("context", model.text().encode(in.get("tokens")));
    } else {
      const bool sample = r.module == "ddim-sample";
      const at::Tensor x = in.get(sample ? "x_T" : "x0");
      const int64_t n = x.size(0);
      DdimOptions opt;
      opt.steps = r.steps.value_or(10);
      opt.guidance = r.guidance.value_or(sample ? 7.5 : 1.0);
      opt.eta = sample ? r.eta.value_or(0.0) : 0.0;
      opt.seed = r.seed;
      opt.record_trajectory = true;
      opt.progress = log_progress;
      const bool cfg = opt.guidance != 1.0;
      std::vector<std::string> branches{"cond"};
      if (cfg) branches.push_back("uncond");
      const MvDreamModel model =
          MvDreamModel::load(r.model_dir, only(true, false, sample, needs_text(in, branches), false, r.precision));
      const auto camera = in.optional("camera");
      const Conditioning cond{branch_context(in, model, "cond", n), camera, in.num_frames()};
      std::optional<Conditioning> uncond;
      if (cfg) uncond = Conditioning{branch_context(in, model, "uncond", n), camera, in.num_frames()};
      metadata["params"] = nlohmann::json{{"steps", opt.steps}, {"guidance", opt.guidance}, {"eta", opt.eta}}.dump();
      const DdimSchedule d = DdimSchedule::make(model.schedule(), opt.steps, opt.eta);
      if (sample) {
        const DdimTrajectory t = ddim_sample(model.unet(), model.schedule(), x, cond, uncond, opt);
        const at::Tensor image = model.decode_latents(t.result);
        out = {{"samples", t.result},
               {"timesteps", vector_tensor(t.timesteps, at::kLong)},
               {"x_steps", t.x_steps},
               {"pred_x0_steps", t.pred_x0_steps},
               {"model_out_steps", t.model_out_steps},
               {"eps_steps", t.eps_steps},
               {"ddim_alphas", vector_tensor(d.alphas, at::kFloat)},
               {"ddim_alphas_prev", vector_tensor(d.alphas_prev, at::kFloat)},
               {"ddim_sqrt_one_minus_alphas", vector_tensor(d.sqrt_one_minus_alphas, at::kFloat)},
               {"image", image},
               {"image_u8", to_uint8_nhwc(image)}};
      } else {
        const DdimTrajectory t = ddim_invert(model.unet(), model.schedule(), x, cond, uncond, opt);
        DdimOptions back = opt;
        back.record_trajectory = false;
        const DdimTrajectory recon = ddim_sample(model.unet(), model.schedule(), t.result, cond, uncond, back);
        out = {{"x_T", t.result},
               {"timesteps", vector_tensor(t.timesteps, at::kLong)},
               {"x_steps", t.x_steps},
               {"eps_steps", t.eps_steps},
               {"model_out_steps", t.model_out_steps},
               {"recon", recon.result}};
      }
    }
  }
  for (auto& [name, t] : out) t = t.contiguous();
  write_safetensors(r.outputs, out, metadata);
  spdlog::info("run-module {}: wrote {} tensors to {} in {:.2f} s", r.module, out.size(), r.outputs, clock.elapsed_s());
}

}  // namespace a3d::tools
