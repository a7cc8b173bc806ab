#include "diffusion/config.h"

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace a3d::diffusion {

namespace {

using nlohmann::json;

template <typename T>
void read_field(const json& j, const char* key, T& out, const std::string& where) {
  if (!j.contains(key)) return;  // absent fields keep the sd-v2-base defaults
  try {
    out = j.at(key).get<T>();
  } catch (const json::exception& e) {
    invalid_argument("{}: field '{}': {}", where, key, e.what());
  }
}

void require_positive(int64_t v, const std::string& field) {
  if (v <= 0) invalid_argument("{} must be positive, got {}", field, v);
}

void require_groupnorm(int64_t channels, const std::string& what) {
  if (channels % 32 != 0)
    invalid_argument("{} has {} channels, not a multiple of the 32 GroupNorm groups", what, channels);
}

void validate(const ModelConfig& c, const std::string& where) {
  try {
    const UNetConfig& u = c.unet;
    require_positive(u.in_channels, "unet.in_channels");
    require_positive(u.out_channels, "unet.out_channels");
    require_positive(u.model_channels, "unet.model_channels");
    require_positive(u.num_res_blocks, "unet.num_res_blocks");
    require_positive(u.context_dim, "unet.context_dim");
    require_positive(u.transformer_depth, "unet.transformer_depth");
    if (u.channel_mult.empty()) invalid_argument("unet.channel_mult is empty");
    if (u.camera_dim < 0) invalid_argument("unet.camera_dim must be >= 0");
    for (int64_t m : u.channel_mult) {
      require_positive(m, "unet.channel_mult entry");
      require_groupnorm(m * u.model_channels, "unet level");
      (void)u.heads_for(m * u.model_channels);
    }
    const VaeConfig& v = c.vae;
    require_positive(v.ch, "vae.ch");
    require_positive(v.z_channels, "vae.z_channels");
    require_positive(v.embed_dim, "vae.embed_dim");
    require_positive(v.num_res_blocks, "vae.num_res_blocks");
    if (v.ch_mult.empty()) invalid_argument("vae.ch_mult is empty");
    for (int64_t m : v.ch_mult) {
      require_positive(m, "vae.ch_mult entry");
      require_groupnorm(m * v.ch, "vae level");
    }
    const TextConfig& t = c.text;
    require_positive(t.width, "text.width");
    require_positive(t.heads, "text.heads");
    require_positive(t.layers, "text.layers");
    require_positive(t.context_length, "text.context_length");
    require_positive(t.vocab_size, "text.vocab_size");
    if (t.width % t.heads != 0) invalid_argument("text.width {} is not divisible by text.heads {}", t.width, t.heads);
    if (t.layer != "penultimate" && t.layer != "last")
      invalid_argument("text.layer must be 'penultimate' or 'last', got '{}'", t.layer);
    if (t.layers_run() < 1) invalid_argument("text.layers leaves no layer to run");
    const ScheduleConfig& s = c.schedule;
    require_positive(s.timesteps, "schedule.timesteps");
    if (!(s.linear_start > 0 && s.linear_end > s.linear_start && s.linear_end < 1))
      invalid_argument("schedule needs 0 < linear_start < linear_end < 1");
    if (!(s.scale_factor > 0)) invalid_argument("schedule.scale_factor must be positive");
  } catch (const Error& e) {
    rethrow_with_context(e, where);
  }
}

}  // namespace

int64_t UNetConfig::heads_for(int64_t channels) const {
  if (num_head_channels > 0) {
    if (channels % num_head_channels != 0)
      invalid_argument("unet: {} channels are not divisible by num_head_channels {}", channels, num_head_channels);
    return channels / num_head_channels;
  }
  if (num_heads <= 0 || channels % num_heads != 0)
    invalid_argument("unet: {} channels cannot be split into num_heads {}", channels, num_heads);
  return num_heads;
}

ModelConfig parse_model_config(const json& j, const std::string& where) {
  if (!j.is_object()) invalid_argument("{}: model config is not a JSON object", where);
  for (const char* section : {"unet", "vae", "text", "schedule"})
    if (!j.contains(section) || !j.at(section).is_object())
      invalid_argument("{}: missing section '{}'", where, section);
  ModelConfig c;
  const json& u = j.at("unet");
  const std::string uw = where + " unet";
  read_field(u, "image_size", c.unet.image_size, uw);
  read_field(u, "in_channels", c.unet.in_channels, uw);
  read_field(u, "out_channels", c.unet.out_channels, uw);
  read_field(u, "model_channels", c.unet.model_channels, uw);
  read_field(u, "attention_resolutions", c.unet.attention_resolutions, uw);
  read_field(u, "num_res_blocks", c.unet.num_res_blocks, uw);
  read_field(u, "channel_mult", c.unet.channel_mult, uw);
  read_field(u, "num_head_channels", c.unet.num_head_channels, uw);
  read_field(u, "num_heads", c.unet.num_heads, uw);
  read_field(u, "transformer_depth", c.unet.transformer_depth, uw);
  read_field(u, "context_dim", c.unet.context_dim, uw);
  if (u.contains("camera_dim") && u.at("camera_dim").is_null()) c.unet.camera_dim = 0;
  else read_field(u, "camera_dim", c.unet.camera_dim, uw);
  bool flag = true;
  read_field(u, "use_spatial_transformer", flag, uw);
  if (!flag) invalid_argument("{}: only use_spatial_transformer = true is supported", uw);
  read_field(u, "use_linear_in_transformer", flag, uw);
  if (!flag) invalid_argument("{}: only use_linear_in_transformer = true is supported", uw);
  flag = false;
  read_field(u, "legacy", flag, uw);
  if (flag) invalid_argument("{}: legacy = true is not supported", uw);

  const json& v = j.at("vae");
  const std::string vw = where + " vae";
  read_field(v, "embed_dim", c.vae.embed_dim, vw);
  if (v.contains("ddconfig")) {
    const json& d = v.at("ddconfig");
    read_field(d, "double_z", c.vae.double_z, vw);
    read_field(d, "z_channels", c.vae.z_channels, vw);
    read_field(d, "resolution", c.vae.resolution, vw);
    read_field(d, "in_channels", c.vae.in_channels, vw);
    read_field(d, "out_ch", c.vae.out_ch, vw);
    read_field(d, "ch", c.vae.ch, vw);
    read_field(d, "ch_mult", c.vae.ch_mult, vw);
    read_field(d, "num_res_blocks", c.vae.num_res_blocks, vw);
    read_field(d, "attn_resolutions", c.vae.attn_resolutions, vw);
  }
  if (!c.vae.double_z) invalid_argument("{}: only double_z = true is supported", vw);

  const json& t = j.at("text");
  const std::string tw = where + " text";
  read_field(t, "width", c.text.width, tw);
  read_field(t, "heads", c.text.heads, tw);
  read_field(t, "layers", c.text.layers, tw);
  read_field(t, "context_length", c.text.context_length, tw);
  read_field(t, "vocab_size", c.text.vocab_size, tw);
  read_field(t, "layer", c.text.layer, tw);

  const json& s = j.at("schedule");
  const std::string sw = where + " schedule";
  read_field(s, "linear_start", c.schedule.linear_start, sw);
  read_field(s, "linear_end", c.schedule.linear_end, sw);
  read_field(s, "timesteps", c.schedule.timesteps, sw);
  read_field(s, "scale_factor", c.schedule.scale_factor, sw);
  if (j.contains("random_weights")) {
    if (!j.at("random_weights").is_boolean()) invalid_argument("{}: random_weights must be true or false", where);
    c.random_weights = j.at("random_weights").get<bool>();
  }
  validate(c, where);
  return c;
}

ModelConfig load_model_config(const std::string& path) {
  std::ifstream in(path);
  if (!in) not_found("{}: cannot open model config", path);
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {
    invalid_argument("{}: not valid JSON: {}", path, e.what());
  }
  return parse_model_config(j, path);
}

json to_json(const ModelConfig& c) {
  const UNetConfig& u = c.unet;
  json unet = {{"image_size", u.image_size},
               {"in_channels", u.in_channels},
               {"out_channels", u.out_channels},
               {"model_channels", u.model_channels},
               {"attention_resolutions", u.attention_resolutions},
               {"num_res_blocks", u.num_res_blocks},
               {"channel_mult", u.channel_mult},
               {"num_head_channels", u.num_head_channels},
               {"num_heads", u.num_heads},
               {"use_spatial_transformer", true},
               {"use_linear_in_transformer", true},
               {"transformer_depth", u.transformer_depth},
               {"context_dim", u.context_dim},
               {"use_checkpoint", false},
               {"legacy", false}};
  if (u.camera_dim > 0) unet["camera_dim"] = u.camera_dim;
  else unet["camera_dim"] = nullptr;
  const VaeConfig& v = c.vae;
  json vae = {{"embed_dim", v.embed_dim},
              {"ddconfig",
               {{"double_z", v.double_z},
                {"z_channels", v.z_channels},
                {"resolution", v.resolution},
                {"in_channels", v.in_channels},
                {"out_ch", v.out_ch},
                {"ch", v.ch},
                {"ch_mult", v.ch_mult},
                {"num_res_blocks", v.num_res_blocks},
                {"attn_resolutions", v.attn_resolutions},
                {"dropout", 0.0}}}};
  const TextConfig& t = c.text;
  json text = {{"width", t.width}, {"heads", t.heads}, {"layers", t.layers},
               {"context_length", t.context_length}, {"vocab_size", t.vocab_size}, {"layer", t.layer}};
  const ScheduleConfig& s = c.schedule;
  json schedule = {{"linear_start", s.linear_start}, {"linear_end", s.linear_end},
                   {"timesteps", s.timesteps}, {"scale_factor", s.scale_factor}};
  json out = {{"unet", unet}, {"vae", vae}, {"text", text}, {"schedule", schedule}};
  if (c.random_weights) out["random_weights"] = true;
  return out;
}

ModelConfig full_size_config() { return ModelConfig{}; }

ModelConfig named_model_config(const std::string& name) {
  if (name == "sd-v2.1-base-4view" || name == "full") return full_size_config();
  if (name == "tiny") {
    ModelConfig c;
    c.unet.image_size = 16;
    c.unet.model_channels = 32;
    c.unet.attention_resolutions = {2, 1};
    c.unet.channel_mult = {1, 2, 2};
    c.unet.num_head_channels = 16;
    c.unet.context_dim = 64;
    c.vae.resolution = 128;
    c.vae.ch = 32;
    c.vae.ch_mult = {1, 1, 2, 2};
    c.text.width = 64;
    c.text.heads = 4;
    c.text.layers = 3;
    return c;
  }
  if (name == "tiny2") {
    // Deliberately different from "tiny": 3 levels with odd multipliers, 8-dim heads (so 4/12
    // heads), one res block, depth-2 transformers, attention only at ds 1 and 4, a 2-level VAE
    // with an extra attention resolution, and a "last"-layer text tower.
    ModelConfig c;
    c.unet.image_size = 8;
    c.unet.model_channels = 32;
    c.unet.channel_mult = {1, 3, 2};
    c.unet.attention_resolutions = {1, 4};
    c.unet.num_res_blocks = 1;
    c.unet.num_head_channels = 8;
    c.unet.transformer_depth = 2;
    c.unet.context_dim = 48;
    c.vae.resolution = 32;
    c.vae.ch = 32;
    c.vae.ch_mult = {1, 2};
    c.vae.num_res_blocks = 1;
    c.vae.attn_resolutions = {16};
    c.text.width = 48;
    c.text.heads = 3;
    c.text.layers = 2;
    c.text.layer = "last";
    validate(c, "tiny2");
    return c;
  }
  std::filesystem::path p(name);
  if (std::filesystem::is_directory(p)) p /= "model.json";
  if (!std::filesystem::exists(p))
    not_found("model config '{}' is neither a built-in name (full, sd-v2.1-base-4view, tiny, tiny2) "
              "nor an existing model.json or model directory", name);
  return load_model_config(p.string());
}

}  // namespace a3d::diffusion
