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
// parse its glTF once and the renderer's geometry cache (keyed by content) keeps hitting.
class ParsedAssetCache {
 public:
  explicit ParsedAssetCache(size_t capacity = 8) : capacity_(capacity) {}
  // The asset of a request (inline bytes or an uploaded digest); throws like load_request_asset.
  std::shared_ptr<const asset::Asset> get(const articulate3d::v1::AssetInput& input,
                                          const AssetStore& store, int64_t max_bytes);

 private:
  size_t capacity_;
  std::mutex mu_;
  std::list<std::pair<std::string, std::shared_ptr<const asset::Asset>>> entries_;
};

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
// the stages that need them report NOT_SERVING with the reason instead. The model is only loaded
// when this server is built with the diffusion stage.
std::shared_ptr<Resident> load_resident(const ServerConfig& config, const ThreadSettings& threads);

}  // namespace a3d::server

namespace a3d::server::detail {
// resident_model.cpp (built with the diffusion stage): loads config.model_dir into `out`.
void load_mvdream(const ServerConfig& config, const ThreadSettings& threads, Resident& out);
}  // namespace a3d::server::detail
