// What the server keeps in memory for its whole life, loaded once at start-up: the renderer, the
// MVDream model directory (config model_dir) and the parsed assets recent jobs used. Stages borrow
// these; none of them loads a model per request.
#pragma once

#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include "articulate3d/v1/articulate3d.pb.h"
#include "core/threads.h"
#include "server/config.h"

namespace a3d::asset {
struct Asset;
}
namespace a3d::render {
class Renderer;
}
namespace a3d::diffusion {
class MvDreamModel;
}
namespace a3d::keypoints {
class FeatureExtractor;
}

namespace a3d::server {

class AssetStore;

// Parsed assets by digest (most recently used first), so that many jobs on one uploaded asset
// parse its glTF once and the renderer's geometry cache (keyed by content) keeps hitting. Bounded
// by the estimated memory of the parsed assets (asset_cache_bytes), not by their number: one
// asset with large textures weighs as much as hundreds of small ones.
class ParsedAssetCache {
 public:
  ParsedAssetCache() = default;
  void configure(int64_t budget_bytes, int64_t max_texture_pixels) {
    budget_bytes_ = budget_bytes;
    max_texture_pixels_ = max_texture_pixels;
  }
  // The asset of a request (inline bytes or an uploaded digest); throws like load_request_asset.
  std::shared_ptr<const asset::Asset> get(const articulate3d::v1::AssetInput& input,
                                          const AssetStore& store, int64_t max_bytes);
  int64_t bytes() const;
  size_t entries() const;

 private:
  struct Entry {
    std::string key;
    std::shared_ptr<const asset::Asset> asset;
    int64_t bytes;
  };
  int64_t budget_bytes_ = 1LL << 30;
  int64_t max_texture_pixels_ = 64LL << 20;
  mutable std::mutex mu_;
  std::list<Entry> entries_;
  int64_t bytes_ = 0;  // guarded by mu_
};

// What a parsed asset holds in memory, roughly: its decoded textures, mesh arrays and source.
int64_t estimated_bytes(const asset::Asset& asset, size_t source_bytes);

struct ResidentModel {
  std::string name;          // "mvdream"
  std::string path;
  bool loaded = false;
  std::string detail;        // what was loaded, or why not
  std::string precision;     // resolved: "f32" | "bf16"
  std::string config_json;   // model.json as read
};

struct Resident {
  std::shared_ptr<render::Renderer> renderer;  // null: no Vulkan device
  std::string renderer_detail;
  std::shared_ptr<const diffusion::MvDreamModel> mvdream;  // null: no model directory / failed
  ResidentModel mvdream_info;
  // Dense features for correspondences from the resident MVDream UNet (null without the model).
  std::shared_ptr<const keypoints::FeatureExtractor> features;
  ParsedAssetCache assets;
};

// Creates the renderer and loads the model directory. Never throws for a missing device or model:
// the stages that need them report NOT_SERVING with the reason instead.
std::shared_ptr<Resident> load_resident(const ServerConfig& config, const ThreadSettings& threads);

}  // namespace a3d::server

namespace a3d::server::detail {
// resident_model.cpp: loads config.model_dir into `out`.
void load_mvdream(const ServerConfig& config, const ThreadSettings& threads, Resident& out);
}  // namespace a3d::server::detail
