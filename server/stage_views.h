// The cameras of a request's ViewSet, shared by the stages that render or solve (render, solve),
// so that a solve sees exactly the views a render of the same request produced (the framing is
// render::rest_framing for all of them).
#pragma once

#include <string>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"
#include "asset/model.h"
#include "render/camera.h"

namespace a3d::server {

// Empty `cameras` = the reference view set (8 views, 256 px by default); otherwise orbit cameras.
std::vector<render::Camera> view_cameras(const articulate3d::v1::ViewSet& views);

// Loads the glTF/GLB bytes of a request with the server's byte limit.
asset::Asset load_request_asset(const std::string& bytes, const std::string& filename,
                                int64_t max_bytes, int64_t max_texture_pixels);

}  // namespace a3d::server
