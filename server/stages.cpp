#include "server/stage.h"

#include <cctype>
#include <cmath>

#include "core/error.h"
#include "server/asset_store.h"
#include "server/render_stage.h"
#include "server/solve_stage.h"
#include "server/model_stages.h"

namespace a3d::server {

void StageRegistry::add(std::unique_ptr<Stage> stage) {
  const pb::JobKind kind = stage->kind();
  stages_[kind] = std::move(stage);
}

Stage* StageRegistry::find(pb::JobKind kind) const {
  auto it = stages_.find(kind);
  return it == stages_.end() ? nullptr : it->second.get();
}

std::vector<Stage*> StageRegistry::all() const {
  std::vector<Stage*> out;
  for (const auto& [kind, stage] : stages_) out.push_back(stage.get());
  return out;
}

const std::vector<StageDescriptor>& public_stages() {
  // Every stage is built into every server; only the diagnostic one can be left out (by config).
  static const std::vector<StageDescriptor> kStages = {
      {pb::JOB_KIND_RENDER, "render", false, ""},
      {pb::JOB_KIND_GENERATE, "generate", true, ""},
      {pb::JOB_KIND_DETECT_KEYPOINTS, "keypoints", false, ""},
      {pb::JOB_KIND_SOLVE_POSE, "solve", false, ""},
      {pb::JOB_KIND_ARTICULATE, "articulate", true, ""},
      {pb::JOB_KIND_DIAGNOSTIC, "diagnostic", false, "diagnostics are disabled (config 'diagnostics')"},
  };
  return kStages;
}

const char* stage_name(pb::JobKind kind) {
  for (const StageDescriptor& d : public_stages())
    if (d.kind == kind) return d.name;
  return "unknown";
}

StageRegistry make_stage_registry(const StageEnvironment& environment) {
  StageRegistry registry;
  registry.set_resident(environment.resident);
  if (environment.config->diagnostics) registry.add(make_diagnostic_stage(environment));
  registry.add(make_render_stage(environment));
  registry.add(make_solve_stage(environment));
  registry.add(make_keypoints_stage(environment));
  registry.add(make_generate_stage(environment));
  registry.add(make_articulate_stage(environment));
  return registry;
}

bool valid_job_id(const std::string& id) {
  if (id.empty() || id.size() > static_cast<size_t>(kMaxJobIdChars)) return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-'))
      return false;
  return id != "." && id != "..";
}

void validate_job_options(const pb::JobOptions& options, const ServerConfig& config) {
  if (!options.job_id().empty() && !valid_job_id(options.job_id()))
    invalid_argument("options.job_id '{}' must be 1..64 characters of [A-Za-z0-9._-]",
                     printable_prefix(options.job_id()));
  // NaN fails both comparisons; +Inf and 1e300 fail the upper one.
  if (!(options.timeout_s() >= 0 && options.timeout_s() <= config.max_timeout_s))
    invalid_argument("options.timeout_s {} is outside [0, {}] (max_timeout_s; 0 = no timeout)",
                     options.timeout_s(), config.max_timeout_s);
}

std::string printable_prefix(const std::string& text, size_t max_chars) {
  std::string out;
  for (size_t i = 0; i < text.size() && out.size() < max_chars; ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    out += c >= 0x20 && c < 0x7f ? static_cast<char>(c) : '?';
  }
  if (text.size() > max_chars) out += "...";
  return out;
}

void validate_asset_input(const pb::AssetInput& asset, const ServerConfig& config) {
  switch (asset.source_case()) {
    case pb::AssetInput::kData: {
      const std::string& data = asset.data();
      if (data.empty()) invalid_argument("asset.data is empty");
      if (static_cast<int64_t>(data.size()) > config.max_asset_bytes)
        invalid_argument("asset.data is {} bytes, over the limit of {}", data.size(),
                         config.max_asset_bytes);
      const bool glb = data.size() >= 12 && data.compare(0, 4, "glTF") == 0;
      size_t first = data.find_first_not_of(" \t\r\n\xEF\xBB\xBF");
      const bool json = first != std::string::npos && data[first] == '{';
      if (!glb && !json)
        invalid_argument("asset.data is neither a GLB (magic 'glTF') nor glTF JSON");
      return;
    }
    case pb::AssetInput::kSha256:
      if (!is_sha256_hex(asset.sha256()))
        invalid_argument("asset.sha256 '{}' is not 64 lower-case hex digits",
                         asset.sha256().substr(0, 80));
      return;
    case pb::AssetInput::SOURCE_NOT_SET:
      invalid_argument("asset is missing: set asset.data or asset.sha256");
  }
}

void validate_view_set(const pb::ViewSet& views, const ServerConfig& config) {
  const int count = views.cameras_size() > 0 ? views.cameras_size() : views.views();
  if (views.views() < 0) invalid_argument("views.views is negative ({})", views.views());
  if (count > config.max_views)
    invalid_argument("{} views requested, over the limit of {}", count, config.max_views);
  if (views.size() < 0 || views.size() > config.max_image_size)
    invalid_argument("views.size {} is outside [1, {}]", views.size(), config.max_image_size);
  for (int i = 0; i < views.cameras_size(); ++i) {
    const pb::CameraSpec& c = views.cameras(i);
    for (float v : {c.elevation_deg(), c.azimuth_deg(), c.distance(), c.fov_y_deg()})
      if (!std::isfinite(v)) invalid_argument("views.cameras[{}] has a non-finite value", i);
    if (c.distance() < 0) invalid_argument("views.cameras[{}].distance is negative", i);
    if (c.fov_y_deg() < 0 || c.fov_y_deg() >= 180)
      invalid_argument("views.cameras[{}].fov_y_deg {} is outside (0, 180)", i, c.fov_y_deg());
  }
}

void validate_prompt(const std::string& prompt, const char* field, const ServerConfig& config,
                     bool required) {
  const bool blank = prompt.find_first_not_of(" \t\r\n") == std::string::npos;
  if (required && blank) invalid_argument("{} is empty", field);
  if (static_cast<int>(prompt.size()) > config.max_prompt_chars)
    invalid_argument("{} is {} characters, over the limit of {}", field, prompt.size(),
                     config.max_prompt_chars);
}

void validate_prompt_list(const google::protobuf::RepeatedPtrField<std::string>& prompts,
                          const char* field, const ServerConfig& config) {
  // Each prompt is a pose solved in the same job: the count bounds the job's run time.
  if (prompts.size() > config.max_more_prompts)
    invalid_argument("{} has {} prompts, over the limit of {} (max_more_prompts)", field,
                     prompts.size(), config.max_more_prompts);
  for (int i = 0; i < prompts.size(); ++i) {
    const std::string name = fmt::format("{}[{}]", field, i);
    validate_prompt(prompts.Get(i), name.c_str(), config, true);
  }
}

void validate_job_id(const std::string& id, const char* field) {
  if (!valid_job_id(id))
    invalid_argument("{} '{}' must be 1..64 characters of [A-Za-z0-9._-]", field, printable_prefix(id));
}

std::string asset_bytes(const pb::AssetInput& asset, const AssetStore& store) {
  if (asset.source_case() == pb::AssetInput::kData) return asset.data();
  return store.get(asset.sha256());
}

}  // namespace a3d::server
