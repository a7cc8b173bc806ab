// An asset's geometry on the device (uploaded once), and the bounded cache that keeps it.
#pragma once

#include <cstddef>
#include <list>
#include <memory>
#include <string>
#include <unordered_map>

#include "asset/model.h"
#include "render/triangle_cull.h"
#include "render/vulkan_device.h"

namespace a3d::render {

struct GpuMesh {
  Buffer vertices;      // gpu::VertexIn per vertex
  Buffer indices;       // u32, 3 per triangle (read by the host cull and resolve)
  Buffer tri_material;  // u32 per triangle, into materials (0 = default material)
  Buffer shading;       // gpu::Shading per vertex
  Buffer materials;     // gpu::MaterialData
  Buffer texels;        // RGBA8 of every texture, concatenated
  uint32_t vertex_count = 0, triangle_count = 0;
  uint32_t influences = 4;
  uint32_t joint_count = 0;  // skin joints the vertices refer to (0: rigid, identity)
  ClosedParts closed;       // see triangle_cull.h: lets the host cull drop back faces of closed parts
  size_t bytes = 0;
};

// Checks that the mesh is renderable (non-empty, indices in range, attribute arrays sized like
// the positions, joint indices inside the skeleton); throws kInvalidArgument naming the problem.
void validate_mesh(const asset::Asset& asset);

// Content key of an asset: its content hash plus a strided fingerprint of the mesh arrays, so an
// edited copy that kept the hash (e.g. a subdivided mesh) does not hit a stale upload.
std::string mesh_key(const asset::Asset& asset);

class MeshCache {
 public:
  MeshCache(const VulkanDevice& device, size_t max_bytes) : device_(device), max_bytes_(max_bytes) {}
  // Not thread-safe; the renderer calls it under its lock.
  std::shared_ptr<GpuMesh> get(const asset::Asset& asset, bool* uploaded = nullptr);
  size_t size() const { return entries_.size(); }
  size_t bytes() const { return bytes_; }

 private:
  using Entry = std::pair<std::string, std::shared_ptr<GpuMesh>>;
  const VulkanDevice& device_;
  size_t max_bytes_;
  size_t bytes_ = 0;
  std::list<Entry> entries_;  // most recently used first
  std::unordered_map<std::string, std::list<Entry>::iterator> index_;
};

}  // namespace a3d::render
