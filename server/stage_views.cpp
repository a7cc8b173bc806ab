#include "server/stage_views.h"

#include "asset/gltf_io.h"
#include "core/error.h"
#include "asset/pose.h"

namespace a3d::server {
namespace {
constexpr int kDefaultViews = 8;
constexpr int kDefaultSize = 256;
}  // namespace

std::vector<render::Camera> view_cameras(const articulate3d::v1::ViewSet& views) {
  const int size = views.size() > 0 ? views.size() : kDefaultSize;
  if (views.cameras_size() == 0)
    return render::reference_views(views.views() > 0 ? views.views() : kDefaultViews, size);
  std::vector<render::Camera> cameras;
  for (const auto& c : views.cameras())
    cameras.push_back(render::orbit_camera(c.elevation_deg(), c.azimuth_deg(),
                                           c.distance() > 0 ? c.distance() : render::kReferenceDistance,
                                           c.fov_y_deg() > 0 ? c.fov_y_deg() : render::kReferenceFovYDeg, size,
                                           size));
  return cameras;
}

asset::Asset load_request_asset(const std::string& bytes, const std::string& filename,
                                int64_t max_bytes, int64_t max_texture_pixels) {
  asset::LoadLimits limits;
  limits.max_bytes = static_cast<size_t>(max_bytes);
  limits.max_texture_pixels = static_cast<size_t>(max_texture_pixels);
  try {
    return asset::load_asset_bytes({reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()},
                                   filename.empty() ? "asset.glb" : filename, limits);
  } catch (const Error& e) {
    // The asset library says RESOURCE_EXHAUSTED for its limits (images, nodes, accessors, pixels),
    // but to a client that code means "retry later" (a full queue); the same asset fails the
    // same way every time, so it is an invalid argument here.
    if (e.code() == ErrorCode::kResourceExhausted)
      throw Error(ErrorCode::kInvalidArgument, fmt::format("{} (a limit of this server)", e.what()));
    throw;
  }
}

}  // namespace a3d::server
