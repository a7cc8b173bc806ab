#include "asset/pose.h"

#include "core/error.h"

namespace a3d::asset {

Eigen::Matrix4f Transform::matrix() const {
  Eigen::Matrix4f m = Eigen::Matrix4f::Identity();
  m.topLeftCorner<3, 3>() = rotation.normalized().toRotationMatrix() * scale.asDiagonal();
  m.topRightCorner<3, 1>() = translation;
  return m;
}

int NodeTree::find(const std::string& name) const {
  for (size_t i = 0; i < nodes.size(); ++i)
    if (nodes[i].name == name) return static_cast<int>(i);
  return -1;
}

int Skeleton::find(const std::string& name) const {
  for (size_t i = 0; i < joints.size(); ++i)
    if (joints[i].name == name) return static_cast<int>(i);
  return -1;
}

Pose rest_pose(const NodeTree& tree) {
  Pose pose;
  pose.local.reserve(tree.nodes.size());
  for (const Node& n : tree.nodes) pose.local.push_back(n.rest);
  return pose;
}

Matrices global_transforms(const NodeTree& tree, const Pose& pose) {
  if (pose.local.size() != tree.nodes.size())
    invalid_argument("pose has {} node transforms, the asset has {} nodes", pose.local.size(),
                     tree.nodes.size());
  Matrices globals(tree.nodes.size(), Eigen::Matrix4f::Identity());
  for (int n : tree.order) {
    const int parent = tree.nodes[n].parent;
    const Eigen::Matrix4f local = pose.local[n].matrix();
    globals[n] = parent < 0 ? local : Eigen::Matrix4f(globals[parent] * local);
  }
  return globals;
}

Matrices skinning_matrices(const Skeleton& skeleton, const Matrices& globals) {
  Matrices out(skeleton.joints.size());
  for (size_t j = 0; j < skeleton.joints.size(); ++j)
    out[j] = globals.at(skeleton.joints[j].node) * skeleton.joints[j].inverse_bind;
  return out;
}

Matrices joint_matrices(const Skeleton& skeleton, const Matrices& globals, int mesh_node) {
  const Eigen::Matrix4f inv_mesh = globals.at(mesh_node).inverse();
  Matrices out = skinning_matrices(skeleton, globals);
  for (auto& m : out) m = inv_mesh * m;
  return out;
}

std::vector<Eigen::Vector3f> skin_positions(const SkinnedMesh& mesh, const Matrices& skinning,
                                            std::vector<Eigen::Vector3f>* normals_out) {
  const size_t n = mesh.positions.size();
  std::vector<Eigen::Vector3f> out(n);
  if (normals_out) normals_out->resize(n);
  for (size_t v = 0; v < n; ++v) {
    Eigen::Matrix4f k = Eigen::Matrix4f::Zero();
    for (int i = 0; i < mesh.influences; ++i) {
      const float w = mesh.weights[v][i];
      if (w != 0.0f) k += w * skinning[mesh.joints[v][i]];
    }
    out[v] = k.topLeftCorner<3, 3>() * mesh.positions[v] + k.topRightCorner<3, 1>();
    if (normals_out) {
      // Inverse-transpose keeps normals perpendicular under non-uniform scale.
      Eigen::Matrix3f nm = k.topLeftCorner<3, 3>().inverse().transpose();
      (*normals_out)[v] = (nm * mesh.normals[v]).normalized();
    }
  }
  return out;
}

std::vector<Eigen::Vector3f> posed_vertices(const Asset& asset, const Pose& pose) {
  return skin_positions(asset.mesh, skinning_matrices(asset.skeleton, global_transforms(asset.tree, pose)));
}

std::vector<Eigen::Vector3f> joint_positions(const Asset& asset, const Pose& pose) {
  const Matrices globals = global_transforms(asset.tree, pose);
  std::vector<Eigen::Vector3f> out;
  out.reserve(asset.skeleton.joints.size());
  for (const auto& j : asset.skeleton.joints) out.push_back(globals[j.node].topRightCorner<3, 1>());
  return out;
}

Pose moved_rigidly(const Asset& asset, const Pose& pose, const Eigen::Isometry3f& motion) {
  const Matrices globals = global_transforms(asset.tree, pose);
  Pose out = pose;
  for (const Skeleton::Joint& joint : asset.skeleton.joints) {
    if (joint.parent >= 0) continue;
    const int node = joint.node, parent = asset.tree.nodes.at(static_cast<size_t>(node)).parent;
    const Eigen::Matrix4f parent_global = parent < 0 ? Eigen::Matrix4f::Identity() : globals[parent];
    // The new local transform puts the node's global one at motion · global.
    const Eigen::Affine3f local(parent_global.inverse() * motion.matrix() * globals[node]);
    Eigen::Matrix3f rotation, scaling;
    local.computeRotationScaling(&rotation, &scaling);
    Transform& t = out.local[static_cast<size_t>(node)];
    t.rotation = Eigen::Quaternionf(rotation).normalized();
    t.translation = local.translation();
  }
  return out;
}

Pose turned_on_floor(const Asset& asset, const Pose& pose, const Eigen::Quaternionf& turn) {
  const Bounds rest = bounds(posed_vertices(asset, rest_pose(asset.tree)));
  Eigen::Isometry3f motion = Eigen::Isometry3f::Identity();
  motion.translate(rest.center()).rotate(turn).translate(-rest.center());
  const float lowest = bounds(posed_vertices(asset, moved_rigidly(asset, pose, motion))).min.y();
  motion.pretranslate(Eigen::Vector3f(0, rest.min.y() - lowest, 0));
  return moved_rigidly(asset, pose, motion);
}

Bounds bounds(const std::vector<Eigen::Vector3f>& points) {
  Bounds b;
  for (const auto& p : points) b.extend(p);
  return b;
}

}  // namespace a3d::asset
