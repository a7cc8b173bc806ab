#include "render/gpu_mesh.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "render/gpu_layout.h"
#include "render/triangle_cull.h"

namespace a3d::render {
namespace {

constexpr VkBufferUsageFlags kStorage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT;

uint64_t fnv1a(uint64_t h, const void* data, size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

// Hashes the size and up to ~4096 evenly spaced elements of an array.
template <typename T>
uint64_t fingerprint(uint64_t h, const std::vector<T>& v) {
  const size_t n = v.size();
  h = fnv1a(h, &n, sizeof n);
  const size_t step = std::max<size_t>(1, n / 4096);
  for (size_t i = 0; i < n; i += step) h = fnv1a(h, &v[i], sizeof(T));
  if (n) h = fnv1a(h, &v[n - 1], sizeof(T));
  return h;
}

uint32_t pack_rgba8(const Eigen::Vector4f& c) {
  uint32_t out = 0;
  for (int i = 0; i < 4; ++i) {
    const float x = std::clamp(c[i], 0.0f, 1.0f);
    out |= static_cast<uint32_t>(x * 255.0f + 0.5f) << (8 * i);
  }
  return out;
}

template <typename T>
Buffer upload(const VulkanDevice& device, const std::vector<T>& data, VkBufferUsageFlags usage) {
  Buffer b = device.create_buffer(data.size() * sizeof(T), usage);
  if (!data.empty()) std::memcpy(b.mapped, data.data(), data.size() * sizeof(T));
  return b;
}

std::vector<Eigen::Vector3f> face_normals(const asset::SkinnedMesh& m) {
  std::vector<Eigen::Vector3f> n(m.positions.size(), Eigen::Vector3f::Zero());
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    const uint32_t a = m.indices[t], b = m.indices[t + 1], c = m.indices[t + 2];
    const Eigen::Vector3f f = (m.positions[b] - m.positions[a]).cross(m.positions[c] - m.positions[a]);
    n[a] += f;
    n[b] += f;
    n[c] += f;
  }
  return n;
}

std::shared_ptr<GpuMesh> upload_mesh(const VulkanDevice& device, const asset::Asset& asset) {
  const asset::SkinnedMesh& m = asset.mesh;
  auto g = std::make_shared<GpuMesh>();
  g->vertex_count = static_cast<uint32_t>(m.vertex_count());
  g->triangle_count = static_cast<uint32_t>(m.triangle_count());
  const bool skinned = !m.weights.empty() && !asset.skeleton.joints.empty();
  g->joint_count = skinned ? static_cast<uint32_t>(asset.skeleton.joints.size()) : 0;
  g->influences = skinned ? static_cast<uint32_t>(m.influences) : 1;
  g->closed = closed_parts(m.positions, m.indices);

  const std::vector<Eigen::Vector3f> computed = m.normals.empty() ? face_normals(m) : std::vector<Eigen::Vector3f>{};
  const std::vector<Eigen::Vector3f>& normals = m.normals.empty() ? computed : m.normals;
  std::vector<gpu::VertexIn> verts(g->vertex_count);
  for (size_t v = 0; v < verts.size(); ++v) {
    gpu::VertexIn& x = verts[v];
    std::memset(&x, 0, sizeof x);
    for (int i = 0; i < 3; ++i) {
      x.position[i] = m.positions[v][i];
      x.normal[i] = normals[v][i];
    }
    x.position[3] = 1.0f;
    if (skinned) {
      for (int i = 0; i < asset::SkinnedMesh::kMaxInfluences; ++i) {
        // Zero-weight slots point at joint 0: the shader adds every slot (0 · M) unbranched, and
        // their stored joint index need not be inside the skeleton.
        const uint32_t joint = m.weights[v][i] != 0.0f ? m.joints[v][i] : 0u;
        x.joints[i / 2] |= joint << (16 * (i % 2));
        (i < 4 ? x.weights0[i] : x.weights1[i - 4]) = m.weights[v][i];
      }
    } else {
      x.weights0[0] = 1.0f;  // rigid: joint 0 is the identity the renderer uploads
    }
  }

  std::vector<gpu::Shading> shading(g->vertex_count);
  for (size_t v = 0; v < shading.size(); ++v) {
    shading[v] = {};
    if (!m.uv0.empty()) {
      shading[v].uv[0] = m.uv0[v].x();
      shading[v].uv[1] = m.uv0[v].y();
    }
    shading[v].color = m.colors.empty() ? 0xffffffffu : pack_rgba8(m.colors[v]);
  }

  std::vector<uint32_t> texels;
  std::vector<int32_t> texture_offset;
  for (const asset::Texture& t : asset.textures) {
    texture_offset.push_back(static_cast<int32_t>(texels.size()));
    const size_t n = static_cast<size_t>(t.width) * t.height;
    const size_t first = texels.size();
    texels.resize(first + n);
    if (n) std::memcpy(texels.data() + first, t.rgba.data(), n * 4);
  }
  const int32_t flags = (m.colors.empty() ? 0 : gpu::kMaterialVertexColors) | (m.uv0.empty() ? 0 : gpu::kMaterialUvs);
  std::vector<gpu::MaterialData> materials(1 + asset.materials.size());
  materials[0] = {{1, 1, 1, 1}, -1, 0, 0, flags};
  for (size_t i = 0; i < asset.materials.size(); ++i) {
    const asset::Material& mat = asset.materials[i];
    gpu::MaterialData& d = materials[i + 1];
    for (int c = 0; c < 4; ++c) d.factor[c] = mat.base_color_factor[c];
    d.texture = -1;
    d.flags = flags;
    const int tex = mat.base_color_texture;
    if (tex >= 0 && tex < static_cast<int>(asset.textures.size()) && asset.textures[tex].width > 0 &&
        asset.textures[tex].height > 0) {
      d.texture = texture_offset[tex];
      d.width = asset.textures[tex].width;
      d.height = asset.textures[tex].height;
    }
  }

  std::vector<uint32_t> tri_material(g->triangle_count, 0);
  for (const auto& s : m.submeshes) {
    if (s.material < 0 || s.material >= static_cast<int>(asset.materials.size())) continue;
    const size_t first = s.first_index / 3, last = std::min<size_t>((s.first_index + s.index_count) / 3, tri_material.size());
    for (size_t t = first; t < last; ++t) tri_material[t] = static_cast<uint32_t>(s.material + 1);
  }

  g->vertices = upload(device, verts, VK_BUFFER_USAGE_VERTEX_BUFFER_BIT);
  g->indices = upload(device, m.indices, kStorage);
  g->tri_material = upload(device, tri_material, kStorage);
  g->shading = upload(device, shading, kStorage);
  g->materials = upload(device, materials, kStorage);
  g->texels = upload(device, texels, kStorage);
  g->bytes = g->vertices.size + g->indices.size + g->tri_material.size + g->shading.size +
             g->materials.size + g->texels.size + g->closed.part_of_triangle.size() * sizeof(uint32_t);
  return g;
}

}  // namespace

void validate_mesh(const asset::Asset& asset) {
  const asset::SkinnedMesh& m = asset.mesh;
  const size_t nv = m.positions.size();
  if (nv == 0 || m.indices.empty()) invalid_argument("render: the mesh is empty ({} vertices, {} indices)", nv, m.indices.size());
  if (m.indices.size() % 3 != 0) invalid_argument("render: index count {} is not a multiple of 3", m.indices.size());
  if (nv > (1u << 28) || m.indices.size() / 3 > (1u << 30))
    invalid_argument("render: mesh too large ({} vertices, {} triangles)", nv, m.indices.size() / 3);
  if (!m.normals.empty() && m.normals.size() != nv) invalid_argument("render: {} normals for {} vertices", m.normals.size(), nv);
  if (!m.uv0.empty() && m.uv0.size() != nv) invalid_argument("render: {} uvs for {} vertices", m.uv0.size(), nv);
  if (!m.colors.empty() && m.colors.size() != nv) invalid_argument("render: {} colours for {} vertices", m.colors.size(), nv);
  for (size_t i = 0; i < m.indices.size(); ++i)
    if (m.indices[i] >= nv) invalid_argument("render: index {} = {} is out of range ({} vertices)", i, m.indices[i], nv);
  for (size_t v = 0; v < nv; ++v)
    if (!m.positions[v].allFinite()) invalid_argument("render: vertex {} has a non-finite position", v);
  if (m.weights.empty() != m.joints.empty() || (!m.weights.empty() && (m.weights.size() != nv || m.joints.size() != nv)))
    invalid_argument("render: {} joint sets and {} weight sets for {} vertices", m.joints.size(), m.weights.size(), nv);
  if (!m.weights.empty() && !asset.skeleton.joints.empty()) {
    if (m.influences != 4 && m.influences != 8) invalid_argument("render: {} influences per vertex (4 or 8 supported)", m.influences);
    const size_t nj = asset.skeleton.joints.size();
    for (size_t v = 0; v < nv; ++v)
      for (int i = 0; i < m.influences; ++i)
        if (m.weights[v][i] != 0.0f && m.joints[v][i] >= nj)
          invalid_argument("render: vertex {} refers to joint {}, the skeleton has {}", v, m.joints[v][i], nj);
  }
}

std::string mesh_key(const asset::Asset& asset) {
  const asset::SkinnedMesh& m = asset.mesh;
  uint64_t h = 1469598103934665603ull;
  h = fingerprint(h, m.positions);
  h = fingerprint(h, m.indices);
  h = fingerprint(h, m.weights);
  h = fingerprint(h, m.uv0);
  h = fingerprint(h, m.colors);
  h = fnv1a(h, &m.influences, sizeof m.influences);
  for (const auto& mat : asset.materials) h = fnv1a(h, mat.base_color_factor.data(), 16);
  for (const auto& t : asset.textures) h = fingerprint(h, t.rgba);
  return fmt::format("{}/{:016x}", asset.content_hash, h);
}

std::shared_ptr<GpuMesh> MeshCache::get(const asset::Asset& asset, bool* uploaded) {
  const std::string key = mesh_key(asset);
  if (uploaded) *uploaded = false;
  if (auto it = index_.find(key); it != index_.end()) {
    entries_.splice(entries_.begin(), entries_, it->second);
    return it->second->second;
  }
  validate_mesh(asset);
  std::shared_ptr<GpuMesh> mesh = upload_mesh(device_, asset);
  if (uploaded) *uploaded = true;
  entries_.emplace_front(key, mesh);
  index_[key] = entries_.begin();
  bytes_ += mesh->bytes;
  spdlog::info("render: uploaded mesh '{}' ({} vertices, {} triangles, {:.1f} MiB; {} closed parts hold {} "
               "triangles, their back faces are culled, the rest is two-sided)", asset.name, mesh->vertex_count,
               mesh->triangle_count, mesh->bytes / 1048576.0, mesh->closed.count, mesh->closed.closed_triangles);
  while (bytes_ > max_bytes_ && entries_.size() > 1) {
    bytes_ -= entries_.back().second->bytes;
    index_.erase(entries_.back().first);
    entries_.pop_back();
  }
  return mesh;
}

}  // namespace a3d::render
