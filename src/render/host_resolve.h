// Deferred resolve on the host: turns a view's triangle-id image from the visibility pass into
// the returned buffers (exact perspective-correct barycentrics of the pixel centre, linear depth,
// shaded colour), writing straight into the caller's images.
//
// Why on the host: on lavapipe a compute shader's scattered storage-buffer loads and stores are
// per-lane scalar loops, which made a device resolve several times slower than this loop; and
// writing here avoids a second copy of every buffer.
#pragma once

#include <cstdint>

#include <Eigen/Core>

#include "render/gpu_layout.h"
#include "render/renderer.h"

namespace a3d::render {

// Read-only views of an uploaded mesh and its skinned vertices (gpu::Shading etc. layouts).
struct ResolveMesh {
  const float* skinned = nullptr;  // per vertex: position xyzw, normal xyzw (framed world)
  const uint32_t* indices = nullptr;
  const uint32_t* tri_material = nullptr;
  const gpu::Shading* shading = nullptr;
  const gpu::MaterialData* materials = nullptr;
  const uint32_t* texels = nullptr;
};

struct ResolveView {
  const uint32_t* ids = nullptr;  // width × height, drawn primitive + 1, 0 = background
  const uint32_t* triangle_of = nullptr;  // drawn primitive → mesh triangle (the culled list)
  uint32_t drawn = 0;
  // Pixels of the small triangles the host rasterised (mesh triangle + 1, 0 = none; see
  // SmallTriangleTarget); null when none. Where both name a triangle the nearer one wins.
  const uint32_t* small_ids = nullptr;
  Eigen::Matrix4f camera_from_world;
  float tan_half_x = 0, tan_half_y = 0;
  int width = 0, height = 0;
};

void resolve_view(const ResolveMesh& mesh, const ResolveView& view, const RenderOptions& options,
                  ViewImages& out);

}  // namespace a3d::render
