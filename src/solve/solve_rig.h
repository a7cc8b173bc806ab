// The asset's kinematics reduced to what a solve varies: the free joints' rotations.
//
// Every node transform that does not change during the solve is folded into constants, so a
// surface point becomes a small tree of free-joint rotations with constant links:
//   F_c = F_parent(c) · K_c · Q_c     (F: the frame right after free joint c's rotation Q_c)
//   x   = fixed + Σ_c F_c · z_c       (z_c: the point's skinning weight routed through joint c)
// which is exact LBS through FK (pose.h) for that point, at a cost of a few affine products per
// free ancestor. Q_c is the rotation relative to the joint's rest rotation: the local transform of
// free joint c is T·(R_rest·Q_c)·S.
#pragma once

#include <map>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "asset/model.h"
#include "asset/pose.h"

namespace a3d::solve {

struct Affine {
  Eigen::Matrix3d linear = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Affine operator*(const Affine& o) const {
    return {linear * o.linear, linear * o.translation + translation};
  }
  // Homogeneous (x, y, z, w) point: linear·xyz + w·translation.
  Eigen::Vector3d apply(const Eigen::Vector4d& p) const {
    return linear * p.head<3>() + p.w() * translation;
  }
  static Affine from(const Eigen::Matrix4d& m) {
    return {m.topLeftCorner<3, 3>(), m.topRightCorner<3, 1>()};
  }
};

// A surface point as a function of the free rotations it depends on.
struct PointModel {
  std::vector<int> chain;         // free-joint indices, parents before children
  std::vector<int> chain_parent;  // index into `chain`, −1 when the parent is the world
  std::vector<Eigen::Vector4d> z;  // per chain entry (w = summed skinning weight)
  Eigen::Vector3d fixed = Eigen::Vector3d::Zero();  // part skinned by joints with no free ancestor
  // Per skeleton root (index into SolveRig::roots()) whose joints skin this point: the summed
  // weight, i.e. how much a world translation of that root moves the point.
  std::vector<std::pair<int, double>> root_weights;
};

class SolveRig {
 public:
  // `base`: the pose every non-free node keeps and whose translation/scale the free joints keep.
  // `free_joints`: skin-joint indices.
  SolveRig(const asset::Asset& asset, const asset::Pose& base, const std::vector<int>& free_joints);

  struct FreeJoint {
    int joint = -1;   // skin-joint index
    int node = -1;    // node index
    int parent = -1;  // free-joint index of the nearest free ancestor, −1 if none
    Affine pre;       // K: from the parent's frame F (or the world) to just before Q
    Eigen::Quaterniond rest_rotation;
    Eigen::Quaterniond initial;  // Q of the base pose (R_rest⁻¹ · R_base)
  };
  const std::vector<FreeJoint>& free_joints() const { return free_; }

  // Throws kInvalidArgument when the triangle is out of range.
  PointModel point(const asset::SurfacePoint& p) const;
  // A virtual point carried rigidly by skin joint `joint`, at `world` in the base pose.
  PointModel joint_point(int joint, const Eigen::Vector3d& world) const;

  // Where a secondary skeleton root (an IK controller: quaternius' hooves hang off their own
  // roots) meets the limb it ends: the nearest skin-weighted joint of the main root's tree, within
  // `max_distance` (world units) of the root in the base pose (`on_rest`: the rest pose). An IK
  // solver keeps the limb's end on its target, so in every pose the root stays where the limb
  // carries it.
  struct RootAttachment {
    int root = -1;        // index into roots()
    int limb_joint = -1;  // skin joint
    PointModel on_limb, on_root;  // both at the root's position in the pose chosen on
  };
  std::vector<RootAttachment> root_attachments(double max_distance, bool on_rest = false) const;

  // Skin joints without a parent joint. One for most rigs (its translation is the global
  // translation); rigs with IK controllers have more (quaternius' feet hang off IK roots).
  const std::vector<int>& roots() const { return roots_; }

  // The asset pose with free joint c at rotation R_rest·q[c] and every root r's skinned part
  // moved by the world-space `root_translations[r]` (empty = none).
  asset::Pose pose(const std::vector<Eigen::Quaterniond>& q,
                   const std::vector<Eigen::Vector3d>& root_translations = {}) const;

 private:
  const asset::Asset& asset_;
  asset::Pose base_;
  std::vector<FreeJoint> free_;
  std::vector<int> anchor_;   // per node: nearest free joint at or above it, −1 if none
  std::vector<Affine> rel_;   // per node: node global = F_anchor · rel (world global if no anchor)
  std::vector<Affine> skin_rel_;  // per skin joint: rel(node) · inverse bind
  std::vector<int> roots_;         // skin-joint indices
  std::vector<int> root_of_joint_;  // per skin joint: index into roots_
  PointModel model(const std::map<int, Eigen::Vector4d>& per_joint) const;
  PointModel joint_point(int joint, const Eigen::Vector3d& world, const asset::Matrices& globals) const;
};

// Per-call working memory of evaluate_point, reused so the solve's inner loop does not allocate.
struct PointScratch {
  std::vector<Affine> before;  // B_c = F_parent · K_c
  std::vector<Affine> after;   // F_c = B_c · Q_c
  std::vector<Eigen::Vector4d> subtree;  // Σ over the chain subtree of (F_d·z_d, weight)
  std::vector<Eigen::Matrix3d> jac;      // output: d x / d ω per chain entry
};

// The frames of every free joint at one set of rotations. A solve computes them once per
// evaluation point (ceres::EvaluationCallback) and every residual block reads its chain from
// them, so the per-point cost is a sum over the chain instead of a small FK pass per point.
struct JointFrames {
  std::vector<Affine> before;                   // B_c = F_parent · K_c
  std::vector<Affine> after;                    // F_c = B_c · Q_c
  std::vector<Eigen::Matrix3d> before_inverse;  // (B_c.linear)⁻¹, for the Jacobians
  std::vector<Eigen::Matrix<double, 3, 4>> tangent;  // 4·(dQ/dω)ᵀ: ω-gradient → ambient quaternion gradient
  // `quaternions[c]`: free joint c's unit quaternion in Eigen coefficient order (x, y, z, w).
  void update(const SolveRig& rig, const double* const* quaternions);
};

// evaluate_point with the chain's frames taken from `frames` (same results and Jacobians).
Eigen::Vector3d evaluate_point(const PointModel& pm, const JointFrames& frames, bool want_jacobian,
                               PointScratch& scratch);

// d q' / d ω of q' = Exp(ω)⊗q at ω = 0, rows in Eigen coefficient order (x, y, z, w). Its
// columns are orthogonal to q with norm 1/2, so J_ω·4·Pᵀ is the ambient gradient of f(q/|q|).
Eigen::Matrix<double, 4, 3> left_plus_jacobian(const Eigen::Quaterniond& q);

// Evaluates a point model. `rotations[k]` is the unit quaternion of chain entry k. With
// `want_jacobian`, scratch.jac[k] receives d x / d ω (3×3) for the left perturbation
// Q_k ← Exp(ω)·Q_k (ω a rotation vector in the frame before Q_k).
Eigen::Vector3d evaluate_point(const PointModel& pm, const SolveRig& rig,
                               const Eigen::Quaterniond* rotations, bool want_jacobian,
                               PointScratch& scratch);

}  // namespace a3d::solve
