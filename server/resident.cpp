#include "server/resident.h"

#include <fstream>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "server/asset_store.h"
#include "asset/model.h"
#include "render/renderer.h"
#include "server/stage_views.h"

namespace a3d::server {

int64_t estimated_bytes(const asset::Asset& asset, size_t source_bytes) {
  const asset::SkinnedMesh& m = asset.mesh;
  int64_t bytes = static_cast<int64_t>(source_bytes);  // the document keeps the encoded buffers
  for (const asset::Texture& t : asset.textures) bytes += static_cast<int64_t>(t.rgba.size());
  bytes += static_cast<int64_t>(m.positions.size() * sizeof(m.positions[0]) +
                                m.normals.size() * sizeof(m.normals[0]) + m.uv0.size() * sizeof(m.uv0[0]) +
                                m.colors.size() * sizeof(m.colors[0]) + m.indices.size() * sizeof(m.indices[0]) +
                                m.joints.size() * sizeof(m.joints[0]) + m.weights.size() * sizeof(m.weights[0]));
  return bytes;
}

std::shared_ptr<const asset::Asset> ParsedAssetCache::get(const articulate3d::v1::AssetInput& input,
                                                          const AssetStore& store, int64_t max_bytes) {
  // Inline bytes are keyed by their digest too; the service stores them before the job runs, so
  // normally every job arrives here with a digest.
  const std::string key =
      input.source_case() == articulate3d::v1::AssetInput::kSha256 ? input.sha256() : sha256_hex(input.data());
  {
    std::lock_guard lock(mu_);
    for (auto it = entries_.begin(); it != entries_.end(); ++it)
      if (it->key == key) {
        entries_.splice(entries_.begin(), entries_, it);
        return it->asset;
      }
  }
  const std::string bytes =
      input.source_case() == articulate3d::v1::AssetInput::kSha256 ? store.get(key) : input.data();
  auto parsed = std::make_shared<const asset::Asset>(
      load_request_asset(bytes, input.filename(), max_bytes, max_texture_pixels_));
  const int64_t size = estimated_bytes(*parsed, bytes.size());
  std::lock_guard lock(mu_);
  if (size > budget_bytes_) return parsed;  // used by this job only, never kept
  for (const Entry& e : entries_)
    if (e.key == key) return e.asset;  // a concurrent job parsed it too
  entries_.push_front({key, parsed, size});
  bytes_ += size;
  while (bytes_ > budget_bytes_) {
    bytes_ -= entries_.back().bytes;
    entries_.pop_back();
  }
  return parsed;
}

int64_t ParsedAssetCache::bytes() const {
  std::lock_guard lock(mu_);
  return bytes_;
}

size_t ParsedAssetCache::entries() const {
  std::lock_guard lock(mu_);
  return entries_.size();
}

std::shared_ptr<Resident> load_resident(const ServerConfig& config, const ThreadSettings& threads) {
  auto resident = std::make_shared<Resident>();
  resident->assets.configure(config.asset_cache_bytes, config.max_texture_pixels);
  render::RendererConfig renderer_config;
  renderer_config.threads = threads;
  renderer_config.max_image_size = config.max_image_size;
  renderer_config.max_views = config.max_views;
  renderer_config.host_small_triangle_centres = config.render_host_small_triangles;
  try {
    resident->renderer = render::Renderer::create(renderer_config);
    const render::RendererInfo info = resident->renderer->info();
    resident->renderer_detail = fmt::format("{} ({})", info.device_name, info.driver);
    spdlog::info("renderer: {}", resident->renderer_detail);
  } catch (const Error& e) {
    spdlog::error("renderer unavailable: {}", e.what());
    resident->renderer_detail = fmt::format("renderer unavailable: {}", e.what());
  }
  ResidentModel& model = resident->mvdream_info;
  model.name = "mvdream";
  model.path = config.model_dir;
  if (config.model_dir.empty()) {
    model.detail = "no model directory configured (config 'model_dir')";
    return resident;
  }
  std::ifstream in(config.model_dir + "/model.json");
  if (in) model.config_json.assign(std::istreambuf_iterator<char>(in), {});
  detail::load_mvdream(config, threads, *resident);
  return resident;
}

}  // namespace a3d::server
