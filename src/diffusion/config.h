// model.json: the architecture of a model directory, mirroring the `params` of MVDream's YAML
// (configs/sd-v2-base.yaml), so the same code builds the full model and any small test config.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace a3d::diffusion {

struct UNetConfig {
  int64_t image_size = 32;  // informational: the network is fully convolutional
  int64_t in_channels = 4;
  int64_t out_channels = 4;
  int64_t model_channels = 320;
  std::vector<int64_t> attention_resolutions{4, 2, 1};  // downsample factors with attention
  int64_t num_res_blocks = 2;
  std::vector<int64_t> channel_mult{1, 2, 4, 4};
  int64_t num_head_channels = 64;  // heads = C / num_head_channels when > 0
  int64_t num_heads = -1;          // used only when num_head_channels <= 0
  int64_t transformer_depth = 1;
  int64_t context_dim = 1024;
  int64_t camera_dim = 16;  // 0 = no camera embedding
  int64_t time_embed_dim() const { return 4 * model_channels; }
  int64_t heads_for(int64_t channels) const;
};

struct VaeConfig {
  int64_t embed_dim = 4;
  int64_t z_channels = 4;
  bool double_z = true;
  int64_t resolution = 256;
  int64_t in_channels = 3;
  int64_t out_ch = 3;
  int64_t ch = 128;
  std::vector<int64_t> ch_mult{1, 2, 4, 4};
  int64_t num_res_blocks = 2;
  std::vector<int64_t> attn_resolutions{};  // resolutions with attention besides the mid block
};

struct TextConfig {
  int64_t width = 1024;
  int64_t heads = 16;
  int64_t layers = 24;
  int64_t context_length = 77;
  int64_t vocab_size = 49408;
  std::string layer = "penultimate";  // "penultimate" (MVDream) or "last"
  int64_t layers_run() const { return layer == "penultimate" ? layers - 1 : layers; }
};

struct ScheduleConfig {
  double linear_start = 0.00085;
  double linear_end = 0.012;
  int64_t timesteps = 1000;
  double scale_factor = 0.18215;
};

struct ModelConfig {
  UNetConfig unet;
  VaeConfig vae;
  TextConfig text;
  ScheduleConfig schedule;
  // model.json "random_weights": true in a directory `init-weights` wrote (seeded random weights,
  // for tests and demos): its images and features run but mean nothing, so nothing picks it
  // automatically where a better method exists.
  bool random_weights = false;
};

// Parses and validates (channel counts divisible by 32 for GroupNorm, heads dividing channels, …);
// errors are kInvalidArgument naming the field. `where` names the source in messages.
ModelConfig parse_model_config(const nlohmann::json& j, const std::string& where);
ModelConfig load_model_config(const std::string& path);
nlohmann::json to_json(const ModelConfig& config);

// sd-v2.1-base-4view (the defaults above).
ModelConfig full_size_config();
// Built-in configs by name: "sd-v2.1-base-4view"/"full", "tiny" (the goldens' tiny config) and
// "tiny2" (other channel counts, heads and layers, for shape generality); otherwise a path to a
// model.json (or a model directory holding one).
ModelConfig named_model_config(const std::string& name_or_path);

}  // namespace a3d::diffusion
