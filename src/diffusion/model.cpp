#include "diffusion/model.h"

#include <filesystem>
#include <fstream>
#include <regex>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::diffusion {

namespace {

namespace fs = std::filesystem;

bool is_schedule_buffer(const std::string& key) {
  static const NamedTensors buffers = schedule_buffers(NoiseSchedule::make(ScheduleConfig{}));
  for (const auto& [name, _] : buffers)
    if (key == name) return true;
  return false;
}

bool starts_with(const std::string& s, const std::string& p) { return s.rfind(p, 0) == 0; }

// Keys a strict reference load has but inference never reads (docs/diffusion.md, "Checkpoint
// keys").
bool known_unused(const std::string& key, const ModelConfig& c, const ModelParts& parts) {
  if (is_schedule_buffer(key)) return true;
  const std::string text = "cond_stage_model.model.";
  if (starts_with(key, text)) {
    if (!parts.text) return true;
    if (key == text + "text_projection" || key == text + "logit_scale" || key == text + "attn_mask") return true;
    static const std::regex block(R"(cond_stage_model\.model\.transformer\.resblocks\.(\d+)\..*)");
    std::smatch m;
    if (std::regex_match(key, m, block)) return std::stoll(m[1].str()) >= c.text.layers_run();
    return false;
  }
  if (starts_with(key, "model.diffusion_model.")) return !parts.unet;
  if (starts_with(key, "first_stage_model.encoder.") || starts_with(key, "first_stage_model.quant_conv."))
    return !parts.vae_encoder;
  if (starts_with(key, "first_stage_model.")) return !parts.vae_decoder && !parts.vae_encoder;
  return false;
}

void cross_check_schedule(const SafetensorsFile& file, const NoiseSchedule& schedule) {
  if (!file.contains("alphas_cumprod")) return;
  const at::Tensor stored = file.tensor("alphas_cumprod", at::kFloat);
  if (!stored.sizes().equals(schedule.alphas_cumprod.sizes()) ||
      !at::allclose(stored, schedule.alphas_cumprod, 1e-6, 1e-6))
    spdlog::warn("{}: stored alphas_cumprod differs from the schedule of model.json; model.json wins", file.path());
}

}  // namespace

MvDreamModel MvDreamModel::load(const std::string& dir, const ModelParts& parts) {
  const fs::path root(dir);
  if (!fs::is_directory(root)) not_found("model directory '{}' does not exist", dir);
  MvDreamModel m;
  m.config_ = load_model_config((root / kConfigFile).string());
  m.schedule_ = NoiseSchedule::make(m.config_.schedule);
  const std::string weights_path = (root / kWeightsFile).string();
  m.precision_ = resolve_precision(parts.precision);
  Weights w = Weights::from_file(weights_path, compute_dtype(m.precision_));
  if (parts.unet) m.unet_ = std::make_shared<MultiViewUNet>(m.config_.unet, w);
  if (parts.vae_encoder || parts.vae_decoder)
    m.vae_ = std::make_shared<AutoencoderKL>(m.config_.vae, w, parts.vae_encoder);
  if (parts.text) m.text_ = std::make_shared<TextEncoder>(m.config_.text, w);
  w.check_unexpected({""}, [&](const std::string& key) { return known_unused(key, m.config_, parts); });
  cross_check_schedule(SafetensorsFile::open(weights_path), m.schedule_);
  if (parts.tokenizer) m.tokenizer_ = std::make_shared<Tokenizer>(Tokenizer::load((root / kVocabFile).string()));
  spdlog::info("model {}: loaded ({}{}{}{}) in {}", dir, parts.unet ? "unet " : "",
               parts.vae_encoder || parts.vae_decoder ? "vae " : "", parts.text ? "text " : "",
               parts.tokenizer ? "tokenizer" : "", to_string(m.precision_));
  return m;
}

MvDreamModel MvDreamModel::random(const ModelConfig& config, uint64_t seed, ModelParts parts) {
  MvDreamModel m;
  m.config_ = config;
  m.config_.random_weights = true;
  m.schedule_ = NoiseSchedule::make(config.schedule);
  m.precision_ = resolve_precision(parts.precision);
  Weights w = Weights::random(seed, compute_dtype(m.precision_));
  if (parts.unet) m.unet_ = std::make_shared<MultiViewUNet>(config.unet, w);
  if (parts.vae_encoder || parts.vae_decoder) m.vae_ = std::make_shared<AutoencoderKL>(config.vae, w, parts.vae_encoder);
  if (parts.text) m.text_ = std::make_shared<TextEncoder>(config.text, w);
  return m;
}

const MultiViewUNet& MvDreamModel::unet() const {
  if (!unet_) fail(ErrorCode::kFailedPrecondition, "model: the UNet was not loaded");
  return *unet_;
}
MultiViewUNet& MvDreamModel::unet() {
  if (!unet_) fail(ErrorCode::kFailedPrecondition, "model: the UNet was not loaded");
  return *unet_;
}
const AutoencoderKL& MvDreamModel::vae() const {
  if (!vae_) fail(ErrorCode::kFailedPrecondition, "model: the VAE was not loaded");
  return *vae_;
}
const TextEncoder& MvDreamModel::text() const {
  if (!text_) fail(ErrorCode::kFailedPrecondition, "model: the text encoder was not loaded");
  return *text_;
}
const Tokenizer& MvDreamModel::tokenizer() const {
  if (!tokenizer_) fail(ErrorCode::kFailedPrecondition, "model: the tokenizer was not loaded");
  return *tokenizer_;
}

at::Tensor MvDreamModel::encode_prompts(const std::vector<std::string>& prompts) const {
  if (prompts.empty()) invalid_argument("encode_prompts: no prompts");
  const auto rows = tokenizer().tokenize(prompts, static_cast<int>(config_.text.context_length));
  at::Tensor ids = at::empty({static_cast<int64_t>(rows.size()), config_.text.context_length}, at::kLong);
  for (size_t i = 0; i < rows.size(); ++i)
    std::copy(rows[i].begin(), rows[i].end(), ids[static_cast<int64_t>(i)].data_ptr<int64_t>());
  return text().encode(ids);
}

at::Tensor MvDreamModel::encode_latents(const at::Tensor& image) const {
  return vae().encode(image).mean * config_.schedule.scale_factor;
}

at::Tensor MvDreamModel::decode_latents(const at::Tensor& z) const {
  return vae().decode(z / config_.schedule.scale_factor);
}

size_t write_random_model(const ModelConfig& config, uint64_t seed, const std::string& dir,
                          const std::string& vocab_path) {
  const fs::path root(dir);
  std::error_code ec;
  fs::create_directories(root, ec);
  if (ec) not_found("init-weights: cannot create '{}': {}", dir, ec.message());
  Weights w = Weights::random(seed);
  { MultiViewUNet unet(config.unet, w); }
  { AutoencoderKL vae(config.vae, w, true); }
  {
    // Every text layer, including the one "penultimate" skips, as the checkpoint has them.
    TextConfig all = config.text;
    all.layer = "last";
    TextEncoder text(all, w);
  }
  const std::string tp = "cond_stage_model.model.";
  w.take(tp + "text_projection", {config.text.width, config.text.width});
  w.take(tp + "logit_scale", {});
  NamedTensors tensors = w.taken();
  for (auto& named : schedule_buffers(NoiseSchedule::make(config.schedule))) tensors.push_back(std::move(named));
  write_safetensors((root / MvDreamModel::kWeightsFile).string(), tensors,
                    {{"format", "pt"}, {"origin", fmt::format("articulate3d-tool init-weights --seed {}", seed)}});
  ModelConfig marked = config;
  marked.random_weights = true;  // whoever loads this directory knows its weights are noise
  std::ofstream(root / MvDreamModel::kConfigFile) << to_json(marked).dump(2) << "\n";
  if (!vocab_path.empty()) {
    fs::copy_file(vocab_path, root / MvDreamModel::kVocabFile, fs::copy_options::overwrite_existing, ec);
    if (ec) not_found("init-weights: cannot copy the vocabulary '{}': {}", vocab_path, ec.message());
  }
  spdlog::info("init-weights: wrote {} tensors to {}", tensors.size(), dir);
  return tensors.size();
}

at::Tensor to_uint8_nhwc(const at::Tensor& image) {
  return ((image.to(at::kFloat) + 1.0) / 2.0).clamp(0.0, 1.0).mul(255.0).to(at::kByte).permute({0, 2, 3, 1}).contiguous();
}

}  // namespace a3d::diffusion
