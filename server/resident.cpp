#include "server/resident.h"

#include <fstream>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "server/asset_store.h"
#if A3D_SERVER_HAVE_RENDER
#include "asset/model.h"
#include "render/renderer.h"
#include "server/stage_views.h"
#endif

namespace a3d::server {

#if A3D_SERVER_HAVE_RENDER
std::shared_ptr<const asset::Asset> ParsedAssetCache::get(const articulate3d::v1::AssetInput& input,
                                                          const AssetStore& store, int64_t max_bytes) {
  // Inline bytes are keyed by their digest too; the service stores them before the job runs, so
  // normally every job arrives here with a digest.
  const std::string key =
      input.source_case() == articulate3d::v1::AssetInput::kSha256 ? input.sha256() : sha256_hex(input.data());
  {
    std::lock_guard lock(mu_);
    for (auto it = entries_.begin(); it != entries_.end(); ++it)
      if (it->first == key) {
        entries_.splice(entries_.begin(), entries_, it);
        return it->second;
      }
  }
  const std::string bytes =
      input.source_case() == articulate3d::v1::AssetInput::kSha256 ? store.get(key) : input.data();
  auto parsed = std::make_shared<const asset::Asset>(
      load_request_asset(bytes, input.filename(), max_bytes));
  std::lock_guard lock(mu_);
  entries_.emplace_front(key, parsed);
  while (entries_.size() > capacity_) entries_.pop_back();
  return parsed;
}
#endif

std::shared_ptr<Resident> load_resident(const ServerConfig& config, const ThreadSettings& threads) {
  auto resident = std::make_shared<Resident>();
#if A3D_SERVER_HAVE_RENDER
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
#else
  resident->renderer_detail = "the renderer (src/render) is not built into this server";
#endif
  ResidentModel& model = resident->mvdream_info;
  model.name = "mvdream";
  model.path = config.model_dir;
  if (config.model_dir.empty()) {
    model.detail = "no model directory configured (config 'model_dir')";
    return resident;
  }
  std::ifstream in(config.model_dir + "/model.json");
  if (in) model.config_json.assign(std::istreambuf_iterator<char>(in), {});
#if A3D_SERVER_HAVE_GENERATE
  detail::load_mvdream(config, threads, *resident);
#else
  model.detail = "the diffusion stage (src/diffusion) is not built into this server";
#endif
  return resident;
}

}  // namespace a3d::server
