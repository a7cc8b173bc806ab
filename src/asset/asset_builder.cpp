#include "asset/asset_builder.h"

#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include <spdlog/spdlog.h>

#include "asset/accessor_reader.h"
#include "core/error.h"

namespace a3d::asset {
namespace {

using tinygltf::Model;

template <typename... Args>
[[noreturn]] void over_limit(fmt::format_string<Args...> f, Args&&... args) {
  fail(ErrorCode::kResourceExhausted, f, std::forward<Args>(args)...);
}

bool all_finite(const std::vector<double>& v) {
  for (double x : v)
    if (!std::isfinite(x) || std::abs(x) > 1e30) return false;
  return true;
}

std::string node_label(const Model& m, int n) {
  return m.nodes[n].name.empty() ? fmt::format("node {}", n) : fmt::format("node {} '{}'", n, m.nodes[n].name);
}

// A glTF matrix as TRS. Shear cannot be represented and is dropped (with the caller warning).
Transform decompose(const Eigen::Matrix4f& m) {
  Transform t;
  t.translation = m.topRightCorner<3, 1>();
  Eigen::Matrix3f r = m.topLeftCorner<3, 3>();
  t.scale = Eigen::Vector3f(r.col(0).norm(), r.col(1).norm(), r.col(2).norm());
  if (r.determinant() < 0) t.scale.x() = -t.scale.x();
  for (int i = 0; i < 3; ++i)
    if (t.scale[i] != 0) r.col(i) /= t.scale[i];
  // Nearest rotation (polar decomposition) keeps slightly non-orthogonal exporter matrices sane.
  Eigen::JacobiSVD<Eigen::Matrix3f> svd(r, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3f rot = svd.matrixU() * svd.matrixV().transpose();
  if (rot.determinant() < 0) rot = -rot;
  t.rotation = Eigen::Quaternionf(rot).normalized();
  return t;
}

struct Builder {
  const Model& m;
  const std::string& name;
  const LoadLimits& limits;
  std::vector<std::string>& warnings;
  Asset& asset;
  std::map<int, int> rigid_carrier_ = {};  // unskinned mesh node → the joint node it rides on

  void warn(std::string message) {
    spdlog::warn("{}: {}", name, message);
    warnings.push_back(std::move(message));
  }

  void build_tree() {
    const size_t n = m.nodes.size();
    if (n > limits.max_nodes) over_limit("{}: {} nodes, the limit is {}", name, n, limits.max_nodes);
    NodeTree& tree = asset.tree;
    tree.nodes.resize(n);
    for (size_t i = 0; i < n; ++i) {
      const auto& src = m.nodes[i];
      Node& node = tree.nodes[i];
      node.name = src.name;
      const std::string label = node_label(m, int(i));
      if (src.mesh >= 0) {
        if (size_t(src.mesh) >= m.meshes.size()) invalid_argument("{}: {} names mesh {}, which does not exist", name, label, src.mesh);
        node.mesh = src.mesh;
      }
      if (src.skin >= 0) {
        if (size_t(src.skin) >= m.skins.size()) invalid_argument("{}: {} names skin {}, which does not exist", name, label, src.skin);
        node.skin = src.skin;
      }
      if (!all_finite(src.translation) || !all_finite(src.rotation) || !all_finite(src.scale) || !all_finite(src.matrix))
        invalid_argument("{}: {} has a NaN, infinite or absurdly large transform", name, label);
      if (src.matrix.size() == 16) {
        Eigen::Matrix4f mat;
        for (int k = 0; k < 16; ++k) mat(k % 4, k / 4) = float(src.matrix[k]);  // glTF is column-major
        node.rest = decompose(mat);
        if ((node.rest.matrix() - mat).cwiseAbs().maxCoeff() > 1e-3f * (1 + mat.cwiseAbs().maxCoeff()))
          warn(fmt::format("{}: its matrix has shear, which a TRS pose cannot keep", label));
      } else if (!src.matrix.empty()) {
        invalid_argument("{}: {} has a matrix of {} numbers, not 16", name, label, src.matrix.size());
      }
      if (!src.translation.empty()) {
        if (src.translation.size() != 3) invalid_argument("{}: {} translation has {} numbers, not 3", name, label, src.translation.size());
        node.rest.translation = Eigen::Vector3f(float(src.translation[0]), float(src.translation[1]), float(src.translation[2]));
      }
      if (!src.rotation.empty()) {
        if (src.rotation.size() != 4) invalid_argument("{}: {} rotation has {} numbers, not 4", name, label, src.rotation.size());
        Eigen::Quaternionf q(float(src.rotation[3]), float(src.rotation[0]), float(src.rotation[1]), float(src.rotation[2]));
        if (q.norm() < 1e-6f) invalid_argument("{}: {} has a zero rotation quaternion", name, label);
        node.rest.rotation = q.normalized();
      }
      if (!src.scale.empty()) {
        if (src.scale.size() != 3) invalid_argument("{}: {} scale has {} numbers, not 3", name, label, src.scale.size());
        node.rest.scale = Eigen::Vector3f(float(src.scale[0]), float(src.scale[1]), float(src.scale[2]));
      }
    }
    for (size_t i = 0; i < n; ++i) {
      for (int c : m.nodes[i].children) {
        if (c < 0 || size_t(c) >= n) invalid_argument("{}: {} has child {}, which does not exist", name, node_label(m, int(i)), c);
        if (size_t(c) == i) invalid_argument("{}: {} is its own child", name, node_label(m, int(i)));
        if (tree.nodes[c].parent >= 0)
          invalid_argument("{}: {} has two parents ({} and {}); the node graph must be a tree", name, node_label(m, c),
                           tree.nodes[c].parent, i);
        tree.nodes[c].parent = int(i);
        tree.nodes[i].children.push_back(c);
      }
    }
    // Scene roots: the default scene (or the first), else every parentless node.
    int scene = m.defaultScene >= 0 ? m.defaultScene : 0;
    if (m.defaultScene >= 0 && size_t(m.defaultScene) >= m.scenes.size())
      invalid_argument("{}: the default scene {} does not exist", name, m.defaultScene);
    if (size_t(scene) < m.scenes.size()) {
      for (int r : m.scenes[scene].nodes) {
        if (r < 0 || size_t(r) >= n) invalid_argument("{}: scene {} names node {}, which does not exist", name, scene, r);
        if (tree.nodes[r].parent >= 0) invalid_argument("{}: scene root {} has a parent", name, node_label(m, r));
        if (std::find(tree.roots.begin(), tree.roots.end(), r) != tree.roots.end())
          invalid_argument("{}: scene {} lists {} twice", name, scene, node_label(m, r));
        tree.roots.push_back(r);
      }
    } else {
      for (size_t i = 0; i < n; ++i)
        if (tree.nodes[i].parent < 0) tree.roots.push_back(int(i));
    }
    // Order: the scene first, then other parentless trees (so every joint has a global transform).
    std::vector<char> seen(n, 0);
    std::vector<int> starts = tree.roots;
    for (size_t i = 0; i < n; ++i)
      if (tree.nodes[i].parent < 0 && std::find(tree.roots.begin(), tree.roots.end(), int(i)) == tree.roots.end())
        starts.push_back(int(i));
    for (int s : starts) {
      size_t head = tree.order.size();
      tree.order.push_back(s);
      seen[s] = 1;
      while (head < tree.order.size()) {
        const int cur = tree.order[head++];
        for (int c : tree.nodes[cur].children) {
          seen[c] = 1;
          tree.order.push_back(c);
        }
      }
    }
    for (size_t i = 0; i < n; ++i)
      if (!seen[i]) invalid_argument("{}: {} is part of a cycle in the node hierarchy", name, node_label(m, int(i)));
  }

  std::vector<char> in_scene() const {
    std::vector<char> reach(asset.tree.nodes.size(), 0);
    std::vector<int> stack = asset.tree.roots;
    while (!stack.empty()) {
      const int n = stack.back();
      stack.pop_back();
      reach[n] = 1;
      for (int c : asset.tree.nodes[n].children) stack.push_back(c);
    }
    return reach;
  }

  // The skinned mesh instances of the scene, and the skin they use.
  std::vector<int> choose_skin() {
    const auto reach = in_scene();
    std::map<int, size_t> weight;  // skin → index count of its instances (a proxy for triangles)
    std::vector<int> unskinned;
    for (int n : asset.tree.order) {
      const Node& node = asset.tree.nodes[n];
      if (!reach[n] || node.mesh < 0) continue;
      if (node.skin < 0) {
        unskinned.push_back(n);
        continue;
      }
      size_t count = 1;
      for (const auto& p : m.meshes[node.mesh].primitives) count += p.attributes.size();
      weight[node.skin] += count;
    }
    if (weight.empty()) {
      if (!m.skins.empty())
        invalid_argument("{} has no skin bound to a mesh in its scene: Articulate3D poses rigged meshes", name);
      invalid_argument("{} has no skin: Articulate3D poses rigged meshes", name);
    }
    int chosen = weight.begin()->first;
    for (auto [skin, w] : weight)
      if (w > weight[chosen]) chosen = skin;
    const auto& skin = m.skins[chosen];
    if (m.skins.size() > 1)
      warn(fmt::format("{} skins; using skin {} '{}' ({} joints); meshes bound to other skins are ignored",
                       m.skins.size(), chosen, skin.name, skin.joints.size()));
    // A mesh without a skin under one of the joints (horns, eyes, a hat) is a rigid prop: it moves
    // with its nearest joint ancestor, so it is rendered, matched and posed as part of the mesh.
    // Any other unskinned mesh stays out (nothing would move it).
    std::set<int> joint_nodes(skin.joints.begin(), skin.joints.end());
    for (int n : unskinned) {
      int carrier = -1;
      for (int p = asset.tree.nodes[n].parent; p >= 0 && carrier < 0; p = asset.tree.nodes[p].parent)
        if (joint_nodes.count(p)) carrier = p;
      if (carrier < 0) {
        warn(fmt::format("{} has a mesh without a skin and no joint above it; it is not part of the posed mesh",
                         node_label(m, n)));
        continue;
      }
      rigid_carrier_[n] = carrier;
      spdlog::info("{}: {} is a rigid part of joint node {}", name, node_label(m, n), node_label(m, carrier));
    }
    std::vector<int> instances;
    for (int n : asset.tree.order)
      if (reach[n] && asset.tree.nodes[n].mesh >= 0 &&
          (asset.tree.nodes[n].skin == chosen || rigid_carrier_.count(n)))
        instances.push_back(n);
    asset.skeleton.skin = chosen;
    return instances;
  }

  void build_skeleton() {
    const int s = asset.skeleton.skin;
    const auto& skin = m.skins[s];
    const std::string what = fmt::format("{}: skin {}", name, s);
    if (skin.joints.empty()) invalid_argument("{} has no joints", what);
    if (skin.joints.size() > limits.max_joints)
      over_limit("{} has {} joints, the limit is {}", what, skin.joints.size(), limits.max_joints);
    if (skin.skeleton >= 0 && size_t(skin.skeleton) >= m.nodes.size())
      invalid_argument("{}: skeleton root node {} does not exist", what, skin.skeleton);
    asset.skeleton.skeleton_root = skin.skeleton;
    std::vector<int> joint_of_node(m.nodes.size(), -1);
    auto& joints = asset.skeleton.joints;
    for (size_t j = 0; j < skin.joints.size(); ++j) {
      const int n = skin.joints[j];
      if (n < 0 || size_t(n) >= m.nodes.size()) invalid_argument("{}: joint {} names node {}, which does not exist", what, j, n);
      if (joint_of_node[n] >= 0) invalid_argument("{}: node {} is listed twice as a joint", what, n);
      joint_of_node[n] = int(j);
      Skeleton::Joint joint;
      joint.node = n;
      joint.name = m.nodes[n].name.empty() ? fmt::format("joint_{}", j) : m.nodes[n].name;
      joints.push_back(joint);
    }
    for (auto& joint : joints) {
      for (int p = asset.tree.nodes[joint.node].parent; p >= 0; p = asset.tree.nodes[p].parent)
        if (joint_of_node[p] >= 0) {
          joint.parent = joint_of_node[p];
          break;
        }
    }
    // glTF asks skin.skeleton to be a common root of the joints (the node or an ancestor of every
    // one). Exporters often name another node; nothing here uses it, so the asset is accepted and
    // the warning says what a glTF validator will report about it.
    if (skin.skeleton >= 0) {
      size_t outside = 0;
      for (const auto& joint : joints) {
        bool under = false;
        for (int p = joint.node; p >= 0 && !under; p = asset.tree.nodes[p].parent) under = p == skin.skeleton;
        outside += !under;
      }
      if (outside > 0)
        warn(fmt::format("skin {}: its skeleton ({}) is not a common root of its joints ({} of {} are not "
                         "under it; the Khronos validator reports SKIN_SKELETON_INVALID); it is not used",
                         s, node_label(m, skin.skeleton), outside, joints.size()));
    }
    if (skin.inverseBindMatrices < 0) {
      warn(fmt::format("skin {} has no inverse bind matrices; using identity", s));
      return;
    }
    const auto ibm = read_float_accessor(m, skin.inverseBindMatrices, {TINYGLTF_TYPE_MAT4}, what + " inverseBindMatrices",
                                         limits.max_accessor_elements);
    if (ibm.count < joints.size())
      invalid_argument("{}: {} inverse bind matrices for {} joints", what, ibm.count, joints.size());
    for (size_t j = 0; j < joints.size(); ++j) {
      Eigen::Matrix4f mat;
      for (int k = 0; k < 16; ++k) mat(k % 4, k / 4) = ibm.values[j * 16 + k];
      joints[j].inverse_bind = mat;
      if (std::abs(mat.topLeftCorner<3, 3>().determinant()) < 1e-12f)
        warn(fmt::format("joint {} '{}': inverse bind matrix is singular", j, joints[j].name));
    }
  }

  void build_mesh(const std::vector<int>& instances) {
    SkinnedMesh& mesh = asset.mesh;
    const size_t joint_count = asset.skeleton.joints.size();
    bool any_uv = false, any_color = false, two_sets = false;
    struct Part {
      size_t first_vertex, vertex_count;
      bool uv, color, normal;
    };
    std::vector<Part> parts;
    for (int node : instances) {
      const int mi = asset.tree.nodes[node].mesh;
      const auto& gmesh = m.meshes[mi];
      for (size_t pi = 0; pi < gmesh.primitives.size(); ++pi) {
        const auto& prim = gmesh.primitives[pi];
        const std::string what = fmt::format("{}: mesh {} '{}' primitive {}", name, mi, gmesh.name, pi);
        if (prim.mode != TINYGLTF_MODE_TRIANGLES && prim.mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
            prim.mode != TINYGLTF_MODE_TRIANGLE_FAN) {
          warn(fmt::format("mesh {} primitive {}: mode {} is not triangles; skipped", mi, pi, prim.mode));
          continue;
        }
        auto attr = [&](const char* key) {
          auto it = prim.attributes.find(key);
          return it == prim.attributes.end() ? -1 : it->second;
        };
        const auto rigid = rigid_carrier_.find(node);
        if (attr("POSITION") < 0) invalid_argument("{} has no POSITION", what);
        if (rigid == rigid_carrier_.end() && (attr("JOINTS_0") < 0 || attr("WEIGHTS_0") < 0))
          invalid_argument("{} is bound to a skin but has no JOINTS_0/WEIGHTS_0", what);
        const size_t remaining = limits.max_vertices - mesh.positions.size();
        const auto pos = read_float_accessor(m, attr("POSITION"), {TINYGLTF_TYPE_VEC3}, what + " POSITION",
                                             limits.max_accessor_elements);
        if (pos.count > remaining)
          over_limit("{}: more than {} vertices, the limit", name, limits.max_vertices);
        const size_t base = mesh.positions.size(), count = pos.count;
        // A rigid prop's vertices go to the bind space of its carrier joint j: skinning computes
        // G_j · IBM_j · v, which must be G_node · p at rest, so v = (G_j · IBM_j)⁻¹ · G_node · p.
        Eigen::Matrix4f to_bind = Eigen::Matrix4f::Identity();
        if (rigid != rigid_carrier_.end()) to_bind = rigid_bind_transform(node, rigid->second);
        for (size_t v = 0; v < count; ++v) {
          const Eigen::Vector4f p(pos.values[3 * v], pos.values[3 * v + 1], pos.values[3 * v + 2], 1.0f);
          mesh.positions.emplace_back((to_bind * p).head<3>());
        }

        // Indices → a triangle list.
        std::vector<uint32_t> idx;
        if (prim.indices >= 0) {
          auto ind = read_uint_accessor(m, prim.indices, {TINYGLTF_TYPE_SCALAR}, what + " indices",
                                        limits.max_accessor_elements);
          idx = std::move(ind.values);
        } else {
          idx.resize(count);
          for (size_t v = 0; v < count; ++v) idx[v] = uint32_t(v);
        }
        for (size_t i = 0; i < idx.size(); ++i)
          if (idx[i] >= count)
            invalid_argument("{}: index {} is {}, out of range for {} vertices", what, i, idx[i], count);
        std::vector<uint32_t> tris;
        if (prim.mode == TINYGLTF_MODE_TRIANGLES) {
          if (idx.size() % 3) warn(fmt::format("mesh {} primitive {}: index count {} is not a multiple of 3", mi, pi, idx.size()));
          tris.assign(idx.begin(), idx.begin() + (idx.size() / 3) * 3);
        } else {
          for (size_t i = 2; i < idx.size(); ++i) {
            const bool strip = prim.mode == TINYGLTF_MODE_TRIANGLE_STRIP;
            uint32_t a = strip ? idx[i - 2] : idx[0], b = idx[i - 1], c = idx[i];
            if (strip && (i % 2)) std::swap(a, b);
            tris.insert(tris.end(), {a, b, c});
          }
        }
        if ((mesh.indices.size() + tris.size()) / 3 > limits.max_triangles)
          over_limit("{}: more than {} triangles, the limit", name, limits.max_triangles);
        SkinnedMesh::Submesh sub;
        sub.first_index = uint32_t(mesh.indices.size());
        sub.index_count = uint32_t(tris.size());
        sub.gltf_mesh = mi;
        sub.gltf_primitive = int(pi);
        sub.node = node;
        if (prim.material >= 0) {
          if (size_t(prim.material) >= m.materials.size())
            invalid_argument("{}: material {} does not exist", what, prim.material);
          sub.material = prim.material;
        }
        for (uint32_t t : tris) mesh.indices.push_back(uint32_t(base + t));
        mesh.submeshes.push_back(sub);

        // Skinning: JOINTS_n/WEIGHTS_n pairs.
        mesh.joints.resize(base + count);
        mesh.weights.resize(base + count);
        for (size_t v = base; v < base + count; ++v) {
          mesh.joints[v].fill(0);
          mesh.weights[v].fill(0.0f);
        }
        if (rigid != rigid_carrier_.end()) {
          const uint16_t j = uint16_t(joint_index_of_node(rigid->second));
          for (size_t v = base; v < base + count; ++v) {
            mesh.joints[v][0] = j;
            mesh.weights[v][0] = 1.0f;
          }
        }
        for (int set = 0; set < 2 && rigid == rigid_carrier_.end(); ++set) {
          const int ja = attr(set ? "JOINTS_1" : "JOINTS_0"), wa = attr(set ? "WEIGHTS_1" : "WEIGHTS_0");
          if (ja < 0 && wa < 0) continue;
          if (ja < 0 || wa < 0) invalid_argument("{}: JOINTS_{} and WEIGHTS_{} must come together", what, set, set);
          if (set) two_sets = true;
          const auto jd = read_uint_accessor(m, ja, {TINYGLTF_TYPE_VEC4}, what + fmt::format(" JOINTS_{}", set),
                                             limits.max_accessor_elements);
          const auto wd = read_float_accessor(m, wa, {TINYGLTF_TYPE_VEC4}, what + fmt::format(" WEIGHTS_{}", set),
                                              limits.max_accessor_elements);
          if (jd.count != count || wd.count != count)
            invalid_argument("{}: JOINTS_{}/WEIGHTS_{} have {}/{} elements for {} vertices", what, set, set, jd.count,
                             wd.count, count);
          for (size_t v = 0; v < count; ++v)
            for (int k = 0; k < 4; ++k) {
              const uint32_t j = jd.values[4 * v + k];
              const float w = wd.values[4 * v + k];
              if (w < 0) invalid_argument("{}: vertex {} has a negative weight {}", what, v, w);
              if (j >= joint_count)
                invalid_argument("{}: vertex {} uses joint {}, out of range for the skin's {} joints", what, v, j,
                                 joint_count);
              mesh.joints[base + v][4 * set + k] = uint16_t(j);
              mesh.weights[base + v][4 * set + k] = w;
            }
        }
        for (size_t v = 0; v < count; ++v) {
          auto& w = mesh.weights[base + v];
          float sum = 0;
          for (float x : w) sum += x;
          if (!(sum > 0)) invalid_argument("{}: vertex {} has weights that are all zero", what, v);
          for (float& x : w) x /= sum;
        }

        Part part{base, count, attr("TEXCOORD_0") >= 0, attr("COLOR_0") >= 0, attr("NORMAL") >= 0};
        any_uv |= part.uv;
        any_color |= part.color;
        parts.push_back(part);
        mesh.normals.resize(base + count, Eigen::Vector3f::Zero());
        if (part.normal) {
          const auto nd = read_float_accessor(m, attr("NORMAL"), {TINYGLTF_TYPE_VEC3}, what + " NORMAL", count);
          if (nd.count != count) invalid_argument("{}: NORMAL has {} elements for {} vertices", what, nd.count, count);
          const Eigen::Matrix3f normal_to_bind = to_bind.topLeftCorner<3, 3>().inverse().transpose();
          for (size_t v = 0; v < count; ++v) {
            Eigen::Vector3f nrm = normal_to_bind * Eigen::Vector3f(nd.values[3 * v], nd.values[3 * v + 1], nd.values[3 * v + 2]);
            mesh.normals[base + v] = nrm.norm() > 0 ? nrm.normalized() : Eigen::Vector3f::UnitY();
          }
        } else {
          compute_normals(sub, base, count);
        }
      }
    }
    if (mesh.positions.empty() || mesh.indices.empty())
      invalid_argument("{}: the skinned meshes have no triangles", name);
    mesh.influences = two_sets ? 8 : 4;
    if (any_uv) mesh.uv0.assign(mesh.positions.size(), Eigen::Vector2f::Zero());
    if (any_color) mesh.colors.assign(mesh.positions.size(), Eigen::Vector4f::Ones());
    // Second pass for UV and colour so that every vertex has one once any primitive does.
    size_t part_index = 0;
    for (int node : instances) {
      const int mi = asset.tree.nodes[node].mesh;
      const auto& gmesh = m.meshes[mi];
      for (size_t pi = 0; pi < gmesh.primitives.size(); ++pi) {
        const auto& prim = gmesh.primitives[pi];
        if (prim.mode != TINYGLTF_MODE_TRIANGLES && prim.mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
            prim.mode != TINYGLTF_MODE_TRIANGLE_FAN)
          continue;
        const Part& part = parts[part_index++];
        const std::string what = fmt::format("{}: mesh {} '{}' primitive {}", name, mi, gmesh.name, pi);
        if (part.uv) {
          const auto uv = read_float_accessor(m, prim.attributes.at("TEXCOORD_0"), {TINYGLTF_TYPE_VEC2},
                                              what + " TEXCOORD_0", part.vertex_count);
          if (uv.count != part.vertex_count) invalid_argument("{}: TEXCOORD_0 has {} elements for {} vertices", what, uv.count, part.vertex_count);
          for (size_t v = 0; v < part.vertex_count; ++v)
            mesh.uv0[part.first_vertex + v] = Eigen::Vector2f(uv.values[2 * v], uv.values[2 * v + 1]);
        }
        if (part.color) {
          const auto col = read_float_accessor(m, prim.attributes.at("COLOR_0"), {TINYGLTF_TYPE_VEC3, TINYGLTF_TYPE_VEC4},
                                               what + " COLOR_0", part.vertex_count);
          if (col.count != part.vertex_count) invalid_argument("{}: COLOR_0 has {} elements for {} vertices", what, col.count, part.vertex_count);
          for (size_t v = 0; v < part.vertex_count; ++v) {
            const float* c = &col.values[col.components * v];
            mesh.colors[part.first_vertex + v] = Eigen::Vector4f(c[0], c[1], c[2], col.components == 4 ? c[3] : 1.0f);
          }
        }
      }
    }
  }

  // The node's rest transform in the scene (every ancestor's rest TRS).
  Eigen::Matrix4f rest_global(int node) const {
    Eigen::Matrix4f g = Eigen::Matrix4f::Identity();
    for (int n = node; n >= 0; n = asset.tree.nodes[n].parent) g = asset.tree.nodes[n].rest.matrix() * g;
    return g;
  }

  int joint_index_of_node(int node) const {
    const auto& joints = asset.skeleton.joints;
    for (size_t j = 0; j < joints.size(); ++j)
      if (joints[j].node == node) return int(j);
    internal_error("{}: joint node {} is not in the skin", name, node);
  }

  // (G_j · IBM_j)⁻¹ · G_node at rest, for a rigid prop on node `node` carried by joint node `carrier`.
  Eigen::Matrix4f rigid_bind_transform(int node, int carrier) const {
    const Eigen::Matrix4f joint_skin = rest_global(carrier) * asset.skeleton.joints[joint_index_of_node(carrier)].inverse_bind;
    const Eigen::Matrix4f to_bind = joint_skin.inverse() * rest_global(node);
    if (!to_bind.allFinite())
      invalid_argument("{}: {} rides on joint node {}, whose skinning matrix cannot be inverted", name,
                       node_label(m, node), carrier);
    return to_bind;
  }

  // Area-weighted vertex normals of one primitive (the cross product's length is twice the area).
  void compute_normals(const SkinnedMesh::Submesh& sub, size_t base, size_t count) {
    SkinnedMesh& mesh = asset.mesh;
    for (uint32_t i = sub.first_index; i + 3 <= sub.first_index + sub.index_count; i += 3) {
      const uint32_t a = mesh.indices[i], b = mesh.indices[i + 1], c = mesh.indices[i + 2];
      const Eigen::Vector3f n = (mesh.positions[b] - mesh.positions[a]).cross(mesh.positions[c] - mesh.positions[a]);
      mesh.normals[a] += n;
      mesh.normals[b] += n;
      mesh.normals[c] += n;
    }
    for (size_t v = base; v < base + count; ++v) {
      const float len = mesh.normals[v].norm();
      mesh.normals[v] = len > 0 && std::isfinite(len) ? Eigen::Vector3f(mesh.normals[v] / len) : Eigen::Vector3f::UnitY();
    }
  }

  void build_materials(const std::vector<Texture>& images) {
    for (size_t i = 0; i < m.materials.size(); ++i) {
      const auto& src = m.materials[i];
      Material mat;
      mat.name = src.name;
      mat.double_sided = src.doubleSided;
      const auto& f = src.pbrMetallicRoughness.baseColorFactor;
      if (f.size() == 4) {
        if (!all_finite(f)) invalid_argument("{}: material {} has a NaN or infinite base colour", name, i);
        mat.base_color_factor = Eigen::Vector4f(float(f[0]), float(f[1]), float(f[2]), float(f[3]));
      }
      const auto& tex = src.pbrMetallicRoughness.baseColorTexture;
      if (tex.index >= 0) {
        if (size_t(tex.index) >= m.textures.size() || m.textures[tex.index].source < 0 ||
            size_t(m.textures[tex.index].source) >= images.size()) {
          warn(fmt::format("material {} '{}': base colour texture {} has no usable image; using the factor only", i,
                           src.name, tex.index));
        } else if (images[m.textures[tex.index].source].width == 0) {
          warn(fmt::format("material {} '{}': base colour image {} could not be decoded; using the factor only", i,
                           src.name, m.textures[tex.index].source));
        } else {
          mat.base_color_texture = m.textures[tex.index].source;
          mat.base_color_uv_set = std::max(0, tex.texCoord);
          if (mat.base_color_uv_set != 0)
            warn(fmt::format("material {} '{}' uses TEXCOORD_{} for its base colour; only TEXCOORD_0 is loaded", i,
                             src.name, mat.base_color_uv_set));
        }
      }
      asset.materials.push_back(mat);
    }
  }

  void build_clips() {
    size_t keyframes = 0;
    for (size_t a = 0; a < m.animations.size(); ++a) {
      const auto& anim = m.animations[a];
      AnimationClip clip;
      clip.name = anim.name.empty() ? fmt::format("clip_{}", a) : anim.name;
      clip.start = std::numeric_limits<float>::infinity();
      clip.end = -std::numeric_limits<float>::infinity();
      const std::string what = fmt::format("{}: animation {} '{}'", name, a, anim.name);
      for (size_t c = 0; c < anim.channels.size(); ++c) {
        const auto& ch = anim.channels[c];
        const std::string cw = fmt::format("{} channel {}", what, c);
        if (ch.sampler < 0 || size_t(ch.sampler) >= anim.samplers.size())
          invalid_argument("{}: sampler {} does not exist", cw, ch.sampler);
        if (ch.target_node < 0) continue;  // animates something other than a node (an extension)
        if (size_t(ch.target_node) >= m.nodes.size()) invalid_argument("{}: node {} does not exist", cw, ch.target_node);
        Channel out;
        out.node = ch.target_node;
        int width;
        if (ch.target_path == "translation") out.path = Channel::Path::kTranslation, width = 3;
        else if (ch.target_path == "rotation") out.path = Channel::Path::kRotation, width = 4;
        else if (ch.target_path == "scale") out.path = Channel::Path::kScale, width = 3;
        else if (ch.target_path == "weights") out.path = Channel::Path::kWeights, width = 0;
        else invalid_argument("{}: unknown target path '{}'", cw, ch.target_path.substr(0, 40));
        const auto& smp = anim.samplers[ch.sampler];
        if (smp.interpolation == "LINEAR") out.interpolation = Channel::Interpolation::kLinear;
        else if (smp.interpolation == "STEP") out.interpolation = Channel::Interpolation::kStep;
        else if (smp.interpolation == "CUBICSPLINE") out.interpolation = Channel::Interpolation::kCubicSpline;
        else invalid_argument("{}: unknown interpolation '{}'", cw, smp.interpolation.substr(0, 40));
        const auto in = read_float_accessor(m, smp.input, {TINYGLTF_TYPE_SCALAR}, cw + " input", limits.max_keyframes);
        if (in.count == 0) invalid_argument("{}: no keyframes", cw);
        for (size_t k = 1; k < in.count; ++k)
          if (in.values[k] < in.values[k - 1]) invalid_argument("{}: key times decrease at key {}", cw, k);
        keyframes += in.count;
        if (keyframes > limits.max_keyframes)
          over_limit("{}: more than {} keyframes in all, the limit", name, limits.max_keyframes);
        const int per_key = out.interpolation == Channel::Interpolation::kCubicSpline ? 3 : 1;
        if (out.path == Channel::Path::kWeights) {
          // Morph weights are not used for posing; only their key times count for the clip's span.
        } else {
          const auto val = read_float_accessor(m, smp.output, {width == 4 ? TINYGLTF_TYPE_VEC4 : TINYGLTF_TYPE_VEC3},
                                               cw + " output", limits.max_keyframes * 3);
          if (val.count != in.count * per_key)
            invalid_argument("{}: {} output values for {} keys ({})", cw, val.count, in.count, smp.interpolation);
          out.values = val.values;
        }
        out.times = in.values;
        clip.start = std::min(clip.start, out.times.front());
        clip.end = std::max(clip.end, out.times.back());
        if (out.path != Channel::Path::kWeights) clip.channels.push_back(std::move(out));
      }
      if (clip.start > clip.end) clip.start = clip.end = 0;
      asset.clips.push_back(std::move(clip));
      // glTF forbids a byte stride on animation accessors' buffer views; the reader copes (it
      // honours the stride), so it is a warning, naming what a glTF validator reports.
      size_t strided = 0;
      for (const auto& smp : anim.samplers)
        for (int acc : {smp.input, smp.output}) {
          if (acc < 0 || size_t(acc) >= m.accessors.size()) continue;
          const int view = m.accessors[acc].bufferView;
          strided += view >= 0 && size_t(view) < m.bufferViews.size() && m.bufferViews[view].byteStride > 0;
        }
      if (strided > 0)
        warn(fmt::format("animation {} '{}': {} sampler accessors sit in buffer views with a byte stride (the "
                         "Khronos validator reports ANIMATION_SAMPLER_ACCESSOR_WITH_BYTESTRIDE); read as strided",
                         a, anim.name, strided));
    }
  }
};

}  // namespace

Asset build_asset(std::shared_ptr<GltfDocument> document, std::vector<Texture> images, const std::string& name,
                  const LoadLimits& limits, std::vector<std::string> warnings) {
  Asset asset;
  Builder b{document->model, name, limits, warnings, asset};
  b.build_tree();
  const std::vector<int> instances = b.choose_skin();
  b.build_skeleton();
  b.build_mesh(instances);
  b.build_materials(images);
  b.build_clips();
  asset.textures = std::move(images);
  std::string stem = std::filesystem::path(name).stem().string();
  if (stem.empty() && !document->model.scenes.empty()) stem = document->model.scenes[0].name;
  asset.name = stem;
  asset.warnings = std::move(warnings);
  asset.document = std::move(document);
  return asset;
}

}  // namespace a3d::asset
