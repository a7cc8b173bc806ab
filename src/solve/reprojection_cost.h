// Ceres cost functions of the pose solve, with analytic Jacobians.
//
// One residual block per correspondence: its parameter blocks are exactly the free rotations the
// point depends on (plus the view rotation / root translations when enabled), so the Jacobian has the
// sparsity of the skeleton and each block costs a few affine products (no per-block FK of the
// whole tree). Rotations are Eigen-order quaternions (x, y, z, w) on EigenQuaternionManifold; the
// Jacobians given to Ceres are the exact ambient gradients of f(q/|q|), which any quaternion
// manifold maps correctly to its tangent space.
#pragma once

#include <vector>

#include <ceres/ceres.h>
#include <Eigen/Core>

#include "render/camera.h"
#include "solve/solve_rig.h"

namespace a3d::solve {

// Everything between a world point and its pixel in one view, in double precision: framing,
// the view's root rotation (φ = scale·θ about the framed origin) and Camera::project's pinhole.
struct ViewProjection {
  double framing_scale = 1;
  Eigen::Vector3d framing_offset = Eigen::Vector3d::Zero();
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // world → camera
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  double fx = 1, fy = 1, cx = 0, cy = 0;
  double near_plane = 0.1;
  double root_scale = 0.1;  // scale-down of the per-view root rotation

  static ViewProjection from(const render::Camera& camera, const render::Framing& framing,
                             double root_scale);
  // Pixel of world point `p` with view rotation θ (nullptr = none); false behind the near plane.
  // `d_point` (2×3) and `d_theta` (2×3), when given, receive the Jacobians.
  bool project(const Eigen::Vector3d& p, const double* theta, Eigen::Vector2d* pixel,
               Eigen::Matrix<double, 2, 3>* d_point = nullptr,
               Eigen::Matrix<double, 2, 3>* d_theta = nullptr) const;
};

// Residual (2): sqrt(weight)·(pixel − target). Parameter blocks, in order: one quaternion (4) per
// chain entry of the point model, then θ (3) if `with_view_rotation`, then, if
// `with_translation`, one world translation (3) per entry of the point's root_weights.
// With `shared_frames`, the chain's frames are read from there instead of being recomputed from
// the quaternion parameters: the caller keeps them current for the parameters being evaluated
// (the solve does so in a ceres::EvaluationCallback).
class ReprojectionCost final : public ceres::CostFunction {
 public:
  ReprojectionCost(const SolveRig* rig, PointModel point, const ViewProjection* view,
                   Eigen::Vector2d target, double sqrt_weight, bool with_view_rotation,
                   bool with_translation, const JointFrames* shared_frames = nullptr);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;
  const PointModel& point() const { return point_; }

 private:
  const SolveRig* rig_;
  PointModel point_;
  const ViewProjection* view_;
  Eigen::Vector2d target_;
  double sqrt_weight_;
  bool with_view_rotation_, with_translation_;
  const JointFrames* shared_frames_;
  mutable PointScratch scratch_;  // a residual block is never evaluated twice at once
  mutable std::vector<Eigen::Quaterniond> rotations_;
};

// Residual (3): sqrt(weight)·2·sign(w)·vec(q), the rotation vector of q for small angles: pulls a
// free rotation toward rest.
class RotationPriorCost final : public ceres::SizedCostFunction<3, 4> {
 public:
  explicit RotationPriorCost(double sqrt_weight) : sqrt_weight_(sqrt_weight) {}
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;
  // Between solves only (the noise-adaptive second stage rescales every prior).
  void set_sqrt_weight(double sqrt_weight) { sqrt_weight_ = sqrt_weight; }
  double sqrt_weight() const { return sqrt_weight_; }

 private:
  double sqrt_weight_;
};

// Residual (3): sqrt(weight)·θ, the prior of a per-view root rotation parameter.
class VectorPriorCost final : public ceres::SizedCostFunction<3, 3> {
 public:
  explicit VectorPriorCost(double sqrt_weight) : sqrt_weight_(sqrt_weight) {}
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;
  // Between solves only (the noise-adaptive second stage rescales every prior).
  void set_sqrt_weight(double sqrt_weight) { sqrt_weight_ = sqrt_weight; }
  double sqrt_weight() const { return sqrt_weight_; }

 private:
  double sqrt_weight_;
};

// Residual (3): sqrt(weight)·scale·(x_limb − x_root), the world gap between a secondary root and
// the end of the limb it hangs from (SolveRig::RootAttachment), `scale` taking world units to
// framed ones. Parameter blocks, in order: quaternions of quaternion_blocks() (free-joint
// indices: the union of both points' chains), then, if `with_translation`, the translations of
// translation_blocks() (root indices). Frames are read from `frames` (kept current by the solve).
class AttachmentCost final : public ceres::CostFunction {
 public:
  AttachmentCost(const SolveRig::RootAttachment& attachment, const JointFrames* frames, double scale,
                 double sqrt_weight, bool with_translation);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;
  const std::vector<int>& quaternion_blocks() const { return quaternions_; }
  const std::vector<int>& translation_blocks() const { return translations_; }
  void set_sqrt_weight(double sqrt_weight) { sqrt_weight_ = sqrt_weight; }
  double sqrt_weight() const { return sqrt_weight_; }

 private:
  PointModel limb_, root_;
  const JointFrames* frames_;
  double scale_, sqrt_weight_;
  bool with_translation_;
  std::vector<int> quaternions_, translations_;
  std::vector<int> limb_block_, root_block_;  // per chain entry: index into quaternions_
  mutable PointScratch scratch_;
};

// Rotation matrix of rotation vector φ and the left Jacobian J_l(φ): Exp(φ + δ) ≈ Exp(J_l·δ)·Exp(φ).
Eigen::Matrix3d rotation_from_vector(const Eigen::Vector3d& phi);
Eigen::Matrix3d left_jacobian(const Eigen::Vector3d& phi);

}  // namespace a3d::solve
