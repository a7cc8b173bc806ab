#include "asset/gltf_save.h"

#include <cmath>
#include <fstream>

#include <spdlog/spdlog.h>

#include "asset/gltf_append.h"
#include "asset/gltf_document.h"
#include "core/error.h"

namespace a3d::asset {
namespace {

const GltfDocument& document_of(const Asset& asset) {
  if (!asset.document)
    fail(ErrorCode::kFailedPrecondition, "asset '{}' has no glTF document to save into (was it loaded?)", asset.name);
  return *asset.document;
}

// A GLB has one BIN chunk, and a writer puts every other buffer into the JSON as a base64 data
// URI (a converted .gltf has several): all buffers become buffer 0, each 4-byte aligned, and
// every buffer view is moved with its bytes.
void merge_buffers(tinygltf::Model& model) {
  if (model.buffers.size() <= 1) return;
  std::vector<size_t> offset(model.buffers.size(), 0);
  std::vector<unsigned char>& bin = model.buffers[0].data;
  for (size_t b = 1; b < model.buffers.size(); ++b) {
    bin.resize((bin.size() + 3) / 4 * 4, 0);
    offset[b] = bin.size();
    bin.insert(bin.end(), model.buffers[b].data.begin(), model.buffers[b].data.end());
  }
  for (tinygltf::BufferView& view : model.bufferViews) {
    if (view.buffer < 0 || size_t(view.buffer) >= offset.size())
      invalid_argument("buffer view names buffer {}, which does not exist", view.buffer);
    view.byteOffset += offset[size_t(view.buffer)];
    view.buffer = 0;
  }
  model.buffers.resize(1);
}

// A copy of the document that serialises as a self-contained GLB: every buffer in the BIN chunk
// and every image stored in a buffer view with its original bytes.
tinygltf::Model self_contained_copy(const GltfDocument& doc) {
  tinygltf::Model model = doc.model;
  if (model.buffers.empty()) model.buffers.emplace_back();
  for (auto& b : model.buffers) b.uri.clear();
  merge_buffers(model);
  for (size_t i = 0; i < model.images.size(); ++i) {
    auto& im = model.images[i];
    im.image.clear();
    if (im.bufferView >= 0 || i >= doc.image_bytes.size() || doc.image_bytes[i].empty()) continue;
    im.bufferView = append_buffer_view(model, 0, doc.image_bytes[i].data(), doc.image_bytes[i].size());
    im.mimeType = doc.image_mime[i];
    im.uri.clear();
  }
  return model;
}

bool same(const Eigen::Vector3f& a, const Eigen::Vector3f& b) { return (a - b).cwiseAbs().maxCoeff() <= 1e-7f; }
// Component-wise on the unit quaternions (q and −q are the same rotation). A test on |a·b| would
// be ill-conditioned: 1 − cos(θ/2) ≈ θ²/8 stays below float resolution up to θ ≈ 1 mrad, so small
// solved rotations were taken for rest and not written.
bool same(const Eigen::Quaternionf& a, const Eigen::Quaternionf& b) {
  const Eigen::Vector4f u = a.normalized().coeffs(), v = b.normalized().coeffs();
  return std::min((u - v).cwiseAbs().maxCoeff(), (u + v).cwiseAbs().maxCoeff()) <= 1e-7f;
}

void check_pose(const Asset& asset, const Pose& pose, size_t index) {
  if (pose.local.size() != asset.tree.nodes.size())
    invalid_argument("pose {} has {} node transforms, the asset '{}' has {} nodes", index, pose.local.size(),
                     asset.name, asset.tree.nodes.size());
  for (size_t n = 0; n < pose.local.size(); ++n) {
    const Transform& t = pose.local[n];
    if (!t.translation.allFinite() || !t.scale.allFinite() || !t.rotation.coeffs().allFinite() ||
        t.rotation.norm() < 1e-6f)
      invalid_argument("pose {}: node {} '{}' has a NaN, infinite or zero transform", index, n, asset.tree.nodes[n].name);
  }
}

struct Changed {
  bool translation = false, rotation = false, scale = false;
  bool any() const { return translation || rotation || scale; }
};

Changed changed(const Transform& rest, const Transform& t) {
  return {!same(rest.translation, t.translation), !same(rest.rotation, t.rotation), !same(rest.scale, t.scale)};
}

void write_node(tinygltf::Node& node, const Transform& rest, const Transform& t) {
  const Changed c = changed(rest, t);
  const bool had_matrix = !node.matrix.empty();
  node.matrix.clear();
  const Eigen::Quaternionf q = t.rotation.normalized();
  // A node that had a matrix gets its full TRS (the matrix carried all three).
  if (c.translation || had_matrix) node.translation = {t.translation.x(), t.translation.y(), t.translation.z()};
  if (c.rotation || had_matrix) node.rotation = {q.x(), q.y(), q.z(), q.w()};
  if (c.scale || had_matrix) node.scale = {t.scale.x(), t.scale.y(), t.scale.z()};
}

void add_pose_clip(tinygltf::Model& model, const Asset& asset, const std::vector<Pose>& poses, const SaveOptions& opt) {
  const size_t n_nodes = asset.tree.nodes.size();
  std::vector<float> times = {0.0f};
  for (size_t i = 0; i < poses.size(); ++i) times.push_back(opt.clip_duration * float(i + 1) / float(poses.size()));
  tinygltf::Animation anim;
  anim.name = opt.clip_name;
  for (const auto& a : model.animations)
    if (a.name == anim.name) {
      anim.name += "_new";
      spdlog::warn("asset {}: a clip named '{}' exists; the pose clip is named '{}'", asset.name, opt.clip_name, anim.name);
      break;
    }
  const int input = append_float_accessor(model, 0, times, TINYGLTF_TYPE_SCALAR, true);
  auto add_channel = [&](int node, const char* path, const std::vector<float>& values, int type) {
    append_linear_channel(model, anim, input, node, path, values, type);
  };
  for (size_t n = 0; n < n_nodes; ++n) {
    const Transform& rest = asset.tree.nodes[n].rest;
    Changed any;
    for (const Pose& p : poses) {
      const Changed c = changed(rest, p.local[n]);
      any.translation |= c.translation;
      any.rotation |= c.rotation;
      any.scale |= c.scale;
    }
    if (!any.any()) continue;
    std::vector<const Transform*> keys = {&rest};
    for (const Pose& p : poses) keys.push_back(&p.local[n]);
    if (any.rotation) {
      std::vector<float> v;
      Eigen::Quaternionf prev = rest.rotation.normalized();
      for (const Transform* k : keys) {
        Eigen::Quaternionf q = k->rotation.normalized();
        if (q.dot(prev) < 0) q.coeffs() = -q.coeffs();  // same hemisphere: the viewer's slerp takes the short way
        prev = q;
        v.insert(v.end(), {q.x(), q.y(), q.z(), q.w()});
      }
      add_channel(int(n), "rotation", v, TINYGLTF_TYPE_VEC4);
    }
    if (any.translation) {
      std::vector<float> v;
      for (const Transform* k : keys) v.insert(v.end(), {k->translation.x(), k->translation.y(), k->translation.z()});
      add_channel(int(n), "translation", v, TINYGLTF_TYPE_VEC3);
    }
    if (any.scale) {
      std::vector<float> v;
      for (const Transform* k : keys) v.insert(v.end(), {k->scale.x(), k->scale.y(), k->scale.z()});
      add_channel(int(n), "scale", v, TINYGLTF_TYPE_VEC3);
    }
  }
  if (!anim.channels.empty()) model.animations.push_back(std::move(anim));
}

}  // namespace

std::vector<uint8_t> save_posed_glb(const Asset& asset, const std::vector<Pose>& poses, const SaveOptions& opt) {
  const GltfDocument& doc = document_of(asset);
  if (poses.empty()) invalid_argument("save: no pose given for asset '{}'", asset.name);
  if (!(opt.clip_duration > 0) || !std::isfinite(opt.clip_duration))
    invalid_argument("save: clip duration {} must be positive", opt.clip_duration);
  for (size_t i = 0; i < poses.size(); ++i) check_pose(asset, poses[i], i);
  if (doc.model.nodes.size() != asset.tree.nodes.size())
    internal_error("asset '{}': its document has {} nodes, its tree {}", asset.name, doc.model.nodes.size(),
                   asset.tree.nodes.size());
  tinygltf::Model model = self_contained_copy(doc);
  if (opt.write_pose_to_nodes) {
    const Pose& last = poses.back();
    for (size_t n = 0; n < model.nodes.size(); ++n)
      if (changed(asset.tree.nodes[n].rest, last.local[n]).any())
        write_node(model.nodes[n], asset.tree.nodes[n].rest, last.local[n]);
  }
  if (!opt.clip_name.empty()) add_pose_clip(model, asset, poses, opt);
  return write_glb(model);
}

std::vector<uint8_t> save_posed_glb(const Asset& asset, const Pose& pose, const SaveOptions& options) {
  return save_posed_glb(asset, std::vector<Pose>{pose}, options);
}

std::vector<uint8_t> save_glb(const Asset& asset) { return write_glb(self_contained_copy(document_of(asset))); }

void write_file(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) invalid_argument("cannot open '{}' for writing", path);
  out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  if (!out) invalid_argument("cannot write '{}'", path);
}

}  // namespace a3d::asset
