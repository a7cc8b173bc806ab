#include "solve/solve_rig.h"

#include <algorithm>
#include <map>

#include "asset/pose.h"
#include "core/error.h"

namespace a3d::solve {
namespace {

Affine trs(const Eigen::Vector3d& t, const Eigen::Quaterniond& r, const Eigen::Vector3d& s) {
  return {r.normalized().toRotationMatrix() * s.asDiagonal(), t};
}

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

}  // namespace

SolveRig::SolveRig(const asset::Asset& asset, const asset::Pose& base,
                   const std::vector<int>& free_joints)
    : asset_(asset), base_(base) {
  const auto& nodes = asset.tree.nodes;
  if (base.local.size() != nodes.size())
    invalid_argument("pose has {} node transforms, the asset has {} nodes", base.local.size(),
                     nodes.size());
  std::vector<int> free_of_node(nodes.size(), -1);
  std::vector<int> joint_of_node(nodes.size(), -1);
  for (int j : free_joints) {
    const int node = asset.skeleton.joints.at(j).node;
    if (node < 0 || node >= static_cast<int>(nodes.size()))
      invalid_argument("skin joint {} refers to node {} which does not exist", j, node);
    joint_of_node[node] = j;
  }
  anchor_.assign(nodes.size(), -1);
  rel_.assign(nodes.size(), Affine{});
  // Parents come first in tree.order, so anchors and constant links are known when needed.
  for (int n : asset.tree.order) {
    const int parent = nodes[n].parent;
    const asset::Transform& local = base.local[n];
    const Eigen::Vector3d t = local.translation.cast<double>();
    const Eigen::Vector3d s = local.scale.cast<double>();
    const Affine parent_rel = parent >= 0 ? rel_[parent] : Affine{};
    const int parent_anchor = parent >= 0 ? anchor_[parent] : -1;
    if (joint_of_node[n] >= 0) {
      FreeJoint f;
      f.joint = joint_of_node[n];
      f.node = n;
      f.parent = parent_anchor;
      f.rest_rotation = nodes[n].rest.rotation.cast<double>().normalized();
      f.pre = parent_rel * trs(t, f.rest_rotation, Eigen::Vector3d::Ones());
      f.initial = (f.rest_rotation.conjugate() * local.rotation.cast<double>().normalized()).normalized();
      free_of_node[n] = static_cast<int>(free_.size());
      free_.push_back(f);
      anchor_[n] = free_of_node[n];
      rel_[n] = Affine{s.asDiagonal(), Eigen::Vector3d::Zero()};
    } else {
      anchor_[n] = parent_anchor;
      rel_[n] = parent_rel * trs(t, local.rotation.cast<double>(), s);
    }
  }
  skin_rel_.resize(asset.skeleton.joints.size());
  for (size_t j = 0; j < asset.skeleton.joints.size(); ++j) {
    const int node = asset.skeleton.joints[j].node;
    skin_rel_[j] = rel_.at(node) * Affine::from(asset.skeleton.joints[j].inverse_bind.cast<double>());
  }
  const auto& joints = asset.skeleton.joints;
  root_of_joint_.assign(joints.size(), -1);
  for (size_t j = 0; j < joints.size(); ++j)
    if (joints[j].parent < 0) root_of_joint_[j] = static_cast<int>(roots_.size()), roots_.push_back(static_cast<int>(j));
  for (size_t j = 0; j < joints.size(); ++j) {
    int top = static_cast<int>(j);
    for (size_t guard = 0; joints[top].parent >= 0 && guard <= joints.size(); ++guard) top = joints[top].parent;
    if (joints[top].parent >= 0) invalid_argument("skin joint {} has a cyclic parent chain", j);
    root_of_joint_[j] = root_of_joint_[top];
  }
}

PointModel SolveRig::point(const asset::SurfacePoint& p) const {
  const asset::SkinnedMesh& mesh = asset_.mesh;
  if (p.triangle >= mesh.triangle_count())
    invalid_argument("triangle {} is out of range (the mesh has {} triangles)", p.triangle,
                     mesh.triangle_count());
  const double bary[3] = {1.0 - p.b1 - p.b2, p.b1, p.b2};
  // Skinning weight per skin joint, as homogeneous bind-space vectors.
  std::map<int, Eigen::Vector4d> per_joint;
  for (int k = 0; k < 3; ++k) {
    const uint32_t v = mesh.indices[3 * p.triangle + k];
    const Eigen::Vector4d pos(mesh.positions[v].x(), mesh.positions[v].y(), mesh.positions[v].z(), 1.0);
    for (int i = 0; i < mesh.influences; ++i) {
      const double w = bary[k] * mesh.weights[v][i];
      if (w == 0.0) continue;
      auto [it, inserted] = per_joint.try_emplace(mesh.joints[v][i], Eigen::Vector4d::Zero());
      it->second += w * pos;
    }
  }
  return model(per_joint);
}

PointModel SolveRig::model(const std::map<int, Eigen::Vector4d>& per_joint) const {
  PointModel pm;
  std::map<int, Eigen::Vector4d> per_free;
  std::map<int, double> per_root;
  for (const auto& [joint, q] : per_joint) {
    per_root[root_of_joint_.at(joint)] += q.w();
    const int node = asset_.skeleton.joints.at(joint).node;
    const Affine& link = skin_rel_[joint];
    const Eigen::Vector3d moved = link.apply(q);
    if (anchor_[node] < 0) {
      pm.fixed += moved;
    } else {
      auto [it, inserted] = per_free.try_emplace(anchor_[node], Eigen::Vector4d::Zero());
      it->second += Eigen::Vector4d(moved.x(), moved.y(), moved.z(), q.w());
    }
  }
  // The chain: every free joint on the way from the influencing anchors up to the world. Free
  // indices follow tree order, so sorting puts parents first.
  pm.root_weights.assign(per_root.begin(), per_root.end());
  std::vector<int> chain;
  for (const auto& [f, z] : per_free)
    for (int c = f; c >= 0; c = free_[c].parent) chain.push_back(c);
  std::sort(chain.begin(), chain.end());
  chain.erase(std::unique(chain.begin(), chain.end()), chain.end());
  pm.chain = chain;
  pm.chain_parent.resize(chain.size(), -1);
  pm.z.assign(chain.size(), Eigen::Vector4d::Zero());
  for (size_t k = 0; k < chain.size(); ++k) {
    const int parent = free_[chain[k]].parent;
    if (parent >= 0)
      pm.chain_parent[k] = static_cast<int>(std::lower_bound(chain.begin(), chain.end(), parent) - chain.begin());
    auto it = per_free.find(chain[k]);
    if (it != per_free.end()) pm.z[k] = it->second;
  }
  return pm;
}

PointModel SolveRig::joint_point(int joint, const Eigen::Vector3d& world) const {
  return joint_point(joint, world, asset::global_transforms(asset_.tree, base_));
}

PointModel SolveRig::joint_point(int joint, const Eigen::Vector3d& world, const asset::Matrices& globals) const {
  const auto& joints = asset_.skeleton.joints;
  if (joint < 0 || joint >= static_cast<int>(joints.size()))
    invalid_argument("skin joint {} is out of range ({} joints)", joint, joints.size());
  const Eigen::Matrix4d skinning =
      globals[joints[joint].node].cast<double>() * joints[joint].inverse_bind.cast<double>();
  const Eigen::Vector4d bind = skinning.inverse() * Eigen::Vector4d(world.x(), world.y(), world.z(), 1.0);
  return model({{joint, bind / bind.w()}});
}

std::vector<SolveRig::RootAttachment> SolveRig::root_attachments(double max_distance, bool on_rest) const {
  if (roots_.size() < 2) return {};
  const auto& joints = asset_.skeleton.joints;
  const auto& mesh = asset_.mesh;
  std::vector<int> skinned_joints(roots_.size(), 0);
  std::vector<bool> deforming(joints.size(), false);
  for (size_t v = 0; v < mesh.vertex_count(); ++v)
    for (int i = 0; i < mesh.influences; ++i)
      if (mesh.weights[v][i] > 0) deforming[mesh.joints[v][i]] = true;
  for (size_t j = 0; j < joints.size(); ++j) skinned_joints[root_of_joint_[j]] += deforming[j];
  // The main body is the root that carries the most skinned joints; it is attached to nothing,
  // and only its joints are limbs (two IK roots side by side must not hold each other).
  const int main_root = static_cast<int>(std::max_element(skinned_joints.begin(), skinned_joints.end()) - skinned_joints.begin());
  const asset::Matrices globals = asset::global_transforms(asset_.tree, on_rest ? asset::rest_pose(asset_.tree) : base_);
  auto position = [&](int joint) { return Eigen::Vector3d(globals[joints[joint].node].topRightCorner<3, 1>().cast<double>()); };
  std::vector<RootAttachment> out;
  for (size_t r = 0; r < roots_.size(); ++r) {
    if (static_cast<int>(r) == main_root) continue;
    const Eigen::Vector3d at = position(roots_[r]);
    int best = -1;
    double best_distance = max_distance;
    for (size_t j = 0; j < joints.size(); ++j) {
      if (!deforming[j] || root_of_joint_[j] != main_root) continue;
      const double d = (position(static_cast<int>(j)) - at).norm();
      if (d <= best_distance) best = static_cast<int>(j), best_distance = d;
    }
    if (best < 0) continue;
    out.push_back({static_cast<int>(r), best, joint_point(best, at, globals), joint_point(roots_[r], at, globals)});
  }
  return out;
}

asset::Pose SolveRig::pose(const std::vector<Eigen::Quaterniond>& q,
                           const std::vector<Eigen::Vector3d>& root_translations) const {
  asset::Pose out = base_;
  for (size_t c = 0; c < free_.size(); ++c) {
    const Eigen::Quaterniond r = (free_[c].rest_rotation * q.at(c).normalized()).normalized();
    out.local[free_[c].node].rotation = r.cast<float>();
  }
  if (!root_translations.empty()) {
    if (root_translations.size() != roots_.size())
      invalid_argument("{} root translations for {} skeleton roots", root_translations.size(), roots_.size());
    // A world translation of a root's global frame moves everything it and its descendants skin
    // by the same amount; written into the root's local translation.
    std::vector<Eigen::Matrix4d> globals(asset_.tree.nodes.size(), Eigen::Matrix4d::Identity());
    for (int n : asset_.tree.order) {
      const int parent = asset_.tree.nodes[n].parent;
      const Eigen::Matrix4d local = out.local[n].matrix().cast<double>();
      globals[n] = parent < 0 ? local : Eigen::Matrix4d(globals[parent] * local);
    }
    for (size_t r = 0; r < roots_.size(); ++r) {
      const int node = asset_.skeleton.joints[roots_[r]].node;
      const int parent = asset_.tree.nodes[node].parent;
      const Eigen::Matrix3d a =
          parent < 0 ? Eigen::Matrix3d::Identity() : Eigen::Matrix3d(globals[parent].topLeftCorner<3, 3>());
      out.local[node].translation += (a.inverse() * root_translations[r]).cast<float>();
    }
  }
  return out;
}

namespace {

// The point x = fixed + Σ_k F_k·z_k over the chain and, with want_jacobian, dx/dω_k for every
// chain entry. `before(k)`, `after(k)` and `before_inverse(k)` give entry k's frames B_k, F_k and
// (B_k.linear)⁻¹, however the caller keeps them (per point or shared per evaluation).
template <typename Before, typename After, typename BeforeInverse>
Eigen::Vector3d sum_over_chain(const PointModel& pm, const Before& before, const After& after,
                               const BeforeInverse& before_inverse, bool want_jacobian, PointScratch& s) {
  const size_t n = pm.chain.size();
  Eigen::Vector3d x = pm.fixed;
  if (!want_jacobian) {
    for (size_t k = 0; k < n; ++k) x += after(k).apply(pm.z[k]);
    return x;
  }
  s.subtree.resize(n);
  for (size_t k = 0; k < n; ++k) {
    const Eigen::Vector3d moved = after(k).apply(pm.z[k]);
    s.subtree[k] << moved, pm.z[k].w();
    x += moved;
  }
  // Children come after parents, so a reverse sweep completes every subtree sum.
  for (size_t k = n; k-- > 0;)
    if (pm.chain_parent[k] >= 0) s.subtree[pm.chain_parent[k]] += s.subtree[k];
  s.jac.resize(n);
  for (size_t k = 0; k < n; ++k) {
    // Subtree points are B·Exp(ω)·h + w·o, so d/dω = −A·[h]× with h = A⁻¹(Σ − w·o).
    const Affine& b = before(k);
    const Eigen::Vector3d h = before_inverse(k) * (s.subtree[k].head<3>() - s.subtree[k].w() * b.translation);
    s.jac[k] = -b.linear * skew(h);
  }
  return x;
}

}  // namespace

Eigen::Vector3d evaluate_point(const PointModel& pm, const SolveRig& rig,
                               const Eigen::Quaterniond* rotations, bool want_jacobian,
                               PointScratch& s) {
  const size_t n = pm.chain.size();
  s.before.resize(n);
  s.after.resize(n);
  const auto& free = rig.free_joints();
  for (size_t k = 0; k < n; ++k) {
    const int parent = pm.chain_parent[k];
    const Affine& pre = free[pm.chain[k]].pre;
    s.before[k] = parent >= 0 ? s.after[parent] * pre : pre;
    s.after[k] = {s.before[k].linear * rotations[k].toRotationMatrix(), s.before[k].translation};
  }
  return sum_over_chain(
      pm, [&](size_t k) -> const Affine& { return s.before[k]; }, [&](size_t k) -> const Affine& { return s.after[k]; },
      [&](size_t k) -> Eigen::Matrix3d { return s.before[k].linear.inverse(); }, want_jacobian, s);
}

Eigen::Matrix<double, 4, 3> left_plus_jacobian(const Eigen::Quaterniond& q) {
  Eigen::Matrix<double, 4, 3> p;
  p.topRows<3>() = 0.5 * (q.w() * Eigen::Matrix3d::Identity() - skew(q.vec()));
  p.row(3) = -0.5 * q.vec().transpose();
  return p;
}

void JointFrames::update(const SolveRig& rig, const double* const* quaternions) {
  const auto& free = rig.free_joints();
  const size_t n = free.size();
  before.resize(n);
  after.resize(n);
  before_inverse.resize(n);
  tangent.resize(n);
  // Free joints are in tree order: a parent's frame is ready before its children need it.
  for (size_t c = 0; c < n; ++c) {
    const double* q = quaternions[c];
    const Eigen::Quaterniond u = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized();
    before[c] = free[c].parent >= 0 ? after[free[c].parent] * free[c].pre : free[c].pre;
    after[c] = {before[c].linear * u.toRotationMatrix(), before[c].translation};
    before_inverse[c] = before[c].linear.inverse();
    tangent[c] = 4.0 * left_plus_jacobian(u).transpose();
  }
}

Eigen::Vector3d evaluate_point(const PointModel& pm, const JointFrames& frames, bool want_jacobian,
                               PointScratch& s) {
  return sum_over_chain(
      pm, [&](size_t k) -> const Affine& { return frames.before[pm.chain[k]]; },
      [&](size_t k) -> const Affine& { return frames.after[pm.chain[k]]; },
      [&](size_t k) -> const Eigen::Matrix3d& { return frames.before_inverse[pm.chain[k]]; }, want_jacobian, s);
}

}  // namespace a3d::solve
