#include "solve/reprojection_cost.h"

#include <algorithm>
#include <cmath>

namespace a3d::solve {
namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

}  // namespace

Eigen::Matrix3d rotation_from_vector(const Eigen::Vector3d& phi) {
  const double a = phi.norm();
  if (a < 1e-12) return Eigen::Matrix3d::Identity() + skew(phi);
  return Eigen::AngleAxisd(a, phi / a).toRotationMatrix();
}

Eigen::Matrix3d left_jacobian(const Eigen::Vector3d& phi) {
  const double a = phi.norm();
  const Eigen::Matrix3d k = skew(phi);
  if (a < 1e-6) return Eigen::Matrix3d::Identity() + 0.5 * k + k * k / 6.0;
  return Eigen::Matrix3d::Identity() + (1 - std::cos(a)) / (a * a) * k +
         (a - std::sin(a)) / (a * a * a) * k * k;
}

ViewProjection ViewProjection::from(const render::Camera& camera, const render::Framing& framing,
                                    double root_scale) {
  ViewProjection v;
  v.framing_scale = framing.scale;
  v.framing_offset = framing.offset.cast<double>();
  v.rotation = camera.world_to_camera.topLeftCorner<3, 3>().cast<double>();
  v.translation = camera.world_to_camera.topRightCorner<3, 1>().cast<double>();
  // Camera::project: u = W/2·(1 + x/(−z·t·aspect)), v = H/2·(1 − y/(−z·t)), t = tan(fov/2).
  const double t = camera.tan_half_fov();
  const double aspect = static_cast<double>(camera.width) / camera.height;
  v.fx = 0.5 * camera.width / (t * aspect);
  v.fy = 0.5 * camera.height / t;
  v.cx = 0.5 * camera.width;
  v.cy = 0.5 * camera.height;
  v.near_plane = camera.near_plane;
  v.root_scale = root_scale;
  return v;
}

bool ViewProjection::project(const Eigen::Vector3d& p, const double* theta, Eigen::Vector2d* pixel,
                             Eigen::Matrix<double, 2, 3>* d_point,
                             Eigen::Matrix<double, 2, 3>* d_theta) const {
  Eigen::Vector3d f = framing_scale * p + framing_offset;
  Eigen::Matrix3d view_rot = Eigen::Matrix3d::Identity();
  Eigen::Vector3d phi = Eigen::Vector3d::Zero();
  if (theta) {
    phi = root_scale * Eigen::Vector3d(theta[0], theta[1], theta[2]);
    view_rot = rotation_from_vector(phi);
    f = view_rot * f;
  }
  const Eigen::Vector3d c = rotation * f + translation;
  const double depth = -c.z();
  if (!(depth > near_plane)) return false;
  const double inv = 1.0 / depth;
  (*pixel) << cx + fx * c.x() * inv, cy - fy * c.y() * inv;
  if (d_point || d_theta) {
    Eigen::Matrix<double, 2, 3> d_cam;
    d_cam << fx * inv, 0, fx * c.x() * inv * inv, 0, -fy * inv, -fy * c.y() * inv * inv;
    const Eigen::Matrix<double, 2, 3> d_framed = d_cam * rotation;
    if (d_point) *d_point = d_framed * view_rot * framing_scale;
    if (d_theta) *d_theta = d_framed * (-skew(f)) * left_jacobian(phi) * root_scale;
  }
  return std::isfinite((*pixel).x()) && std::isfinite((*pixel).y());
}

ReprojectionCost::ReprojectionCost(const SolveRig* rig, PointModel point, const ViewProjection* view,
                                   Eigen::Vector2d target, double sqrt_weight,
                                   bool with_view_rotation, bool with_translation,
                                   const JointFrames* shared_frames)
    : rig_(rig),
      point_(std::move(point)),
      view_(view),
      target_(target),
      sqrt_weight_(sqrt_weight),
      with_view_rotation_(with_view_rotation),
      with_translation_(with_translation),
      shared_frames_(shared_frames) {
  set_num_residuals(2);
  auto* sizes = mutable_parameter_block_sizes();
  sizes->assign(point_.chain.size(), 4);
  if (with_view_rotation_) sizes->push_back(3);
  if (with_translation_) sizes->insert(sizes->end(), point_.root_weights.size(), 3);
  rotations_.resize(point_.chain.size());
}

bool ReprojectionCost::Evaluate(double const* const* parameters, double* residuals,
                                double** jacobians) const {
  const size_t n = point_.chain.size();
  if (!shared_frames_) {
    for (size_t k = 0; k < n; ++k) {
      const double* q = parameters[k];
      rotations_[k] = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized();
    }
  }
  size_t next = n;
  const double* theta = with_view_rotation_ ? parameters[next++] : nullptr;
  const size_t first_translation = next;
  const bool want = jacobians != nullptr;
  Eigen::Vector3d x = shared_frames_ ? evaluate_point(point_, *shared_frames_, want, scratch_)
                                     : evaluate_point(point_, *rig_, rotations_.data(), want, scratch_);
  if (with_translation_) {
    for (size_t r = 0; r < point_.root_weights.size(); ++r)
      x += point_.root_weights[r].second * Eigen::Map<const Eigen::Vector3d>(parameters[first_translation + r]);
  }
  Eigen::Vector2d pixel;
  Eigen::Matrix<double, 2, 3> d_point, d_theta;
  if (!view_->project(x, theta, &pixel, want ? &d_point : nullptr,
                      want && theta ? &d_theta : nullptr))
    return false;
  Eigen::Map<Eigen::Vector2d> res(residuals);
  res = sqrt_weight_ * (pixel - target_);
  if (!want) return true;
  const Eigen::Matrix<double, 2, 3> d_scaled = sqrt_weight_ * d_point;
  for (size_t k = 0; k < n; ++k) {
    if (!jacobians[k]) continue;
    Eigen::Map<Eigen::Matrix<double, 2, 4, Eigen::RowMajor>> j(jacobians[k]);
    if (shared_frames_)
      j = (d_scaled * scratch_.jac[k]) * shared_frames_->tangent[point_.chain[k]];
    else
      j = (d_scaled * scratch_.jac[k]) * 4.0 * left_plus_jacobian(rotations_[k]).transpose();
  }
  next = n;
  if (theta) {
    if (jacobians[next]) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> j(jacobians[next]);
      j = sqrt_weight_ * d_theta;
    }
    ++next;
  }
  if (with_translation_) {
    for (size_t r = 0; r < point_.root_weights.size(); ++r) {
      if (!jacobians[first_translation + r]) continue;
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> j(jacobians[first_translation + r]);
      j = point_.root_weights[r].second * d_scaled;
    }
  }
  return true;
}

bool RotationPriorCost::Evaluate(double const* const* parameters, double* residuals,
                                 double** jacobians) const {
  const double* q = parameters[0];
  const Eigen::Quaterniond u = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized();
  const double sign = u.w() < 0 ? -1.0 : 1.0;
  Eigen::Map<Eigen::Vector3d> res(residuals);
  res = sqrt_weight_ * 2.0 * sign * u.vec();
  if (jacobians && jacobians[0]) {
    // Ambient gradient of the unit quaternion's vector part; its radial part is irrelevant
    // because every quaternion manifold's plus-Jacobian is tangent to the sphere.
    Eigen::Map<Eigen::Matrix<double, 3, 4, Eigen::RowMajor>> j(jacobians[0]);
    j.setZero();
    j.leftCols<3>() = sqrt_weight_ * 2.0 * sign * Eigen::Matrix3d::Identity();
  }
  return true;
}

bool VectorPriorCost::Evaluate(double const* const* parameters, double* residuals,
                               double** jacobians) const {
  Eigen::Map<Eigen::Vector3d> res(residuals);
  res = sqrt_weight_ * Eigen::Map<const Eigen::Vector3d>(parameters[0]);
  if (jacobians && jacobians[0]) {
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> j(jacobians[0]);
    j = sqrt_weight_ * Eigen::Matrix3d::Identity();
  }
  return true;
}

AttachmentCost::AttachmentCost(const SolveRig::RootAttachment& a, const JointFrames* frames, double scale,
                               double sqrt_weight, bool with_translation)
    : limb_(a.on_limb), root_(a.on_root), frames_(frames), scale_(scale), sqrt_weight_(sqrt_weight),
      with_translation_(with_translation) {
  auto index_of = [](std::vector<int>& list, int value) {
    auto it = std::find(list.begin(), list.end(), value);
    if (it != list.end()) return static_cast<int>(it - list.begin());
    list.push_back(value);
    return static_cast<int>(list.size()) - 1;
  };
  for (int c : limb_.chain) limb_block_.push_back(index_of(quaternions_, c));
  for (int c : root_.chain) root_block_.push_back(index_of(quaternions_, c));
  if (with_translation_) {
    for (const auto& [r, w] : limb_.root_weights) index_of(translations_, r);
    for (const auto& [r, w] : root_.root_weights) index_of(translations_, r);
  }
  set_num_residuals(3);
  auto* sizes = mutable_parameter_block_sizes();
  sizes->assign(quaternions_.size(), 4);
  sizes->insert(sizes->end(), translations_.size(), 3);
}

bool AttachmentCost::Evaluate(double const* const* parameters, double* residuals, double** jacobians) const {
  const bool want = jacobians != nullptr;
  const size_t nq = quaternions_.size();
  auto translation_of = [&](int root) {
    const size_t i = std::find(translations_.begin(), translations_.end(), root) - translations_.begin();
    return Eigen::Map<const Eigen::Vector3d>(parameters[nq + i]);
  };
  // Both points in turn: +limb, −root.
  Eigen::Vector3d gap = Eigen::Vector3d::Zero();
  if (want)
    for (size_t b = 0; b < nq + translations_.size(); ++b)
      if (jacobians[b]) Eigen::Map<Eigen::VectorXd>(jacobians[b], 3 * (b < nq ? 4 : 3)).setZero();
  const double k = sqrt_weight_ * scale_;
  for (int side = 0; side < 2; ++side) {
    const PointModel& pm = side == 0 ? limb_ : root_;
    const std::vector<int>& blocks = side == 0 ? limb_block_ : root_block_;
    const double sign = side == 0 ? 1.0 : -1.0;
    Eigen::Vector3d x = evaluate_point(pm, *frames_, want, scratch_);
    if (with_translation_)
      for (const auto& [r, w] : pm.root_weights) x += w * translation_of(r);
    gap += sign * x;
    if (!want) continue;
    for (size_t e = 0; e < pm.chain.size(); ++e) {
      double* jac = jacobians[blocks[e]];
      if (!jac) continue;
      Eigen::Map<Eigen::Matrix<double, 3, 4, Eigen::RowMajor>> j(jac);
      j += sign * k * scratch_.jac[e] * frames_->tangent[pm.chain[e]];
    }
    if (with_translation_)
      for (const auto& [r, w] : pm.root_weights) {
        const size_t i = std::find(translations_.begin(), translations_.end(), r) - translations_.begin();
        if (!jacobians[nq + i]) continue;
        Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> j(jacobians[nq + i]);
        j += sign * k * w * Eigen::Matrix3d::Identity();
      }
  }
  Eigen::Map<Eigen::Vector3d> residual(residuals);
  residual = k * gap;
  return true;
}

}  // namespace a3d::solve
