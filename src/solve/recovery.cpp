#include "solve/recovery.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

#include "asset/pose.h"
#include "core/error.h"

namespace a3d::solve {

SurfaceBuffer rasterize(const asset::SkinnedMesh& mesh, const std::vector<Eigen::Vector3f>& verts,
                        const render::Framing& framing, const render::Camera& camera) {
  SurfaceBuffer buf;
  buf.width = camera.width;
  buf.height = camera.height;
  const size_t pixels = static_cast<size_t>(buf.width) * buf.height;
  buf.triangle.assign(pixels, -1);
  buf.b1.assign(pixels, 0);
  buf.b2.assign(pixels, 0);
  buf.depth.assign(pixels, std::numeric_limits<float>::infinity());
  std::vector<Eigen::Vector2f> px(verts.size());
  std::vector<float> depth(verts.size());
  for (size_t i = 0; i < verts.size(); ++i) {
    const Eigen::Vector3f f = framing.apply(verts[i]);
    px[i] = camera.project(f);
    depth[i] = camera.depth(f);
  }
  for (size_t t = 0; t < mesh.triangle_count(); ++t) {
    const uint32_t i0 = mesh.indices[3 * t], i1 = mesh.indices[3 * t + 1], i2 = mesh.indices[3 * t + 2];
    if (!(depth[i0] > camera.near_plane && depth[i1] > camera.near_plane && depth[i2] > camera.near_plane))
      continue;
    const Eigen::Vector2f a = px[i0], b = px[i1], c = px[i2];
    const float area = (b - a).x() * (c - a).y() - (b - a).y() * (c - a).x();
    if (std::abs(area) < 1e-12f) continue;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({a.x(), b.x(), c.x()}))));
    const int x1 = std::min(buf.width - 1, static_cast<int>(std::ceil(std::max({a.x(), b.x(), c.x()}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({a.y(), b.y(), c.y()}))));
    const int y1 = std::min(buf.height - 1, static_cast<int>(std::ceil(std::max({a.y(), b.y(), c.y()}))));
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) {
        const Eigen::Vector2f p(x + 0.5f, y + 0.5f);
        // Screen-space barycentrics, then perspective-corrected with 1/depth.
        const float l1 = ((p - a).x() * (c - a).y() - (p - a).y() * (c - a).x()) / area;
        const float l2 = ((b - a).x() * (p - a).y() - (b - a).y() * (p - a).x()) / area;
        const float l0 = 1 - l1 - l2;
        if (l0 < 0 || l1 < 0 || l2 < 0) continue;
        const float w0 = l0 / depth[i0], w1 = l1 / depth[i1], w2 = l2 / depth[i2];
        const float inv = 1.0f / (w0 + w1 + w2);
        const float d = inv;
        const size_t k = static_cast<size_t>(y) * buf.width + x;
        if (d >= buf.depth[k]) continue;
        buf.depth[k] = d;
        buf.triangle[k] = static_cast<int32_t>(t);
        buf.b1[k] = w1 * inv;
        buf.b2[k] = w2 * inv;
      }
    }
  }
  return buf;
}

namespace {

Eigen::Vector3f surface_position(const asset::SkinnedMesh& mesh, const std::vector<Eigen::Vector3f>& v,
                                 const asset::SurfacePoint& p) {
  const uint32_t* tri = &mesh.indices[3 * p.triangle];
  return (1 - p.b1 - p.b2) * v[tri[0]] + p.b1 * v[tri[1]] + p.b2 * v[tri[2]];
}

}  // namespace

std::vector<ViewObservations> synthesize_correspondences(const asset::Asset& asset,
                                                         const render::Framing& framing,
                                                         const std::vector<render::Camera>& cameras,
                                                         const asset::Pose& start,
                                                         const asset::Pose& target,
                                                         const SyntheticOptions& o) {
  if (o.per_view <= 0) invalid_argument("synthetic correspondences: per_view {} must be positive", o.per_view);
  const std::vector<Eigen::Vector3f> start_verts = asset::posed_vertices(asset, start);
  const std::vector<Eigen::Vector3f> target_verts = asset::posed_vertices(asset, target);
  std::mt19937 rng(o.seed);
  std::normal_distribution<float> noise(0.0f, 1.0f);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  std::vector<ViewObservations> views;
  for (const render::Camera& cam : cameras) {
    const SurfaceBuffer start_buf = rasterize(asset.mesh, start_verts, framing, cam);
    const SurfaceBuffer target_buf = rasterize(asset.mesh, target_verts, framing, cam);
    std::vector<int> start_fg, target_fg;
    for (int k = 0; k < cam.width * cam.height; ++k) {
      if (start_buf.triangle[k] >= 0) start_fg.push_back(k);
      if (target_buf.triangle[k] >= 0) target_fg.push_back(k);
    }
    ViewObservations view{cam, {}};
    if (start_fg.empty() || target_fg.empty()) {
      views.push_back(std::move(view));
      continue;
    }
    std::shuffle(start_fg.begin(), start_fg.end(), rng);
    for (int k : start_fg) {
      if (static_cast<int>(view.correspondences.size()) >= o.per_view) break;
      const asset::SurfacePoint sp{static_cast<uint32_t>(start_buf.triangle[k]), start_buf.b1[k], start_buf.b2[k]};
      const Eigen::Vector3f framed = framing.apply(surface_position(asset.mesh, target_verts, sp));
      const Eigen::Vector2f pix = cam.project(framed);
      const int x = static_cast<int>(std::floor(pix.x())), y = static_cast<int>(std::floor(pix.y()));
      if (x < 0 || y < 0 || x >= cam.width || y >= cam.height) continue;
      if (cam.depth(framed) > target_buf.depth[static_cast<size_t>(y) * cam.width + x] + o.depth_tolerance)
        continue;  // hidden in the target view: no detector would see it
      view.correspondences.push_back({sp, pix, 1.0f});
    }
    for (Correspondence& c : view.correspondences) {
      if (o.noise_px > 0) c.target += o.noise_px * Eigen::Vector2f(noise(rng), noise(rng));
    }
    const int outliers = static_cast<int>(std::lround(o.outlier_fraction * view.correspondences.size()));
    for (int i = 0; i < outliers; ++i) {
      const int k = target_fg[static_cast<size_t>(unit(rng) * target_fg.size()) % target_fg.size()];
      view.correspondences[i].target = Eigen::Vector2f(k % cam.width + unit(rng), k / cam.width + unit(rng));
    }
    views.push_back(std::move(view));
  }
  return views;
}

asset::Pose representable_pose(const asset::Asset& asset, const asset::Pose& pose) {
  if (pose.local.size() != asset.tree.nodes.size())
    invalid_argument("representable pose: {} node transforms for {} nodes", pose.local.size(), asset.tree.nodes.size());
  asset::Pose out = pose;
  for (const auto& joint : asset.skeleton.joints) {
    if (joint.parent < 0) continue;  // a root's translation is a solve parameter
    out.local[joint.node].translation = asset.tree.nodes[joint.node].rest.translation;
    out.local[joint.node].scale = asset.tree.nodes[joint.node].rest.scale;
  }
  return out;
}

asset::Pose nearest_representable_pose(const asset::Asset& asset, const asset::Pose& pose) {
  const asset::Pose start = representable_pose(asset, pose);
  const std::vector<Eigen::Vector3f> goal = asset::joint_positions(asset, pose);
  const auto& joints = asset.skeleton.joints;
  // Parameters: a rotation increment per joint (axis-angle, applied after its start rotation) and a
  // translation increment per root joint. Levenberg–Marquardt on the joint positions
  // with a forward-difference Jacobian: a few hundred parameters and residuals at most, each
  // evaluation one forward-kinematics pass.
  std::vector<int> roots;
  for (size_t j = 0; j < joints.size(); ++j)
    if (joints[j].parent < 0) roots.push_back(static_cast<int>(j));
  const int n_params = 3 * static_cast<int>(joints.size() + roots.size());
  const auto apply = [&](const Eigen::VectorXd& x) {
    asset::Pose p = start;
    for (size_t j = 0; j < joints.size(); ++j) {
      const Eigen::Vector3d w = x.segment<3>(3 * static_cast<Eigen::Index>(j));
      if (w.norm() > 0)
        p.local[joints[j].node].rotation =
            (p.local[joints[j].node].rotation * Eigen::Quaternionf(Eigen::AngleAxisf(
                 static_cast<float>(w.norm()), (w / w.norm()).cast<float>()))).normalized();
    }
    for (size_t r = 0; r < roots.size(); ++r)
      p.local[joints[roots[r]].node].translation +=
          x.segment<3>(3 * static_cast<Eigen::Index>(joints.size() + r)).cast<float>();
    return p;
  };
  const auto residuals = [&](const Eigen::VectorXd& x) {
    const std::vector<Eigen::Vector3f> at = asset::joint_positions(asset, apply(x));
    std::vector<double> out;
    for (size_t j = 0; j < at.size(); ++j)
      for (int k = 0; k < 3; ++k) out.push_back(static_cast<double>(at[j][k]) - goal[j][k]);
    return Eigen::Map<Eigen::VectorXd>(out.data(), static_cast<Eigen::Index>(out.size())).eval();
  };
  Eigen::VectorXd x = Eigen::VectorXd::Zero(n_params);
  Eigen::VectorXd r = residuals(x);
  if (r.size() == 0) return start;
  double cost = r.squaredNorm(), lambda = 1e-3;
  const double step = 1e-4;
  for (int iteration = 0; iteration < 100 && cost > 0; ++iteration) {
    Eigen::MatrixXd jac(r.size(), n_params);
    for (int i = 0; i < n_params; ++i) {
      Eigen::VectorXd xi = x;
      xi[i] += step;
      jac.col(i) = (residuals(xi) - r) / step;
    }
    const Eigen::MatrixXd jtj = jac.transpose() * jac;
    const Eigen::VectorXd jtr = jac.transpose() * r;
    bool improved = false;
    for (int attempt = 0; attempt < 10 && !improved; ++attempt) {
      Eigen::MatrixXd damped = jtj;
      damped.diagonal().array() += lambda * (1.0 + jtj.diagonal().array());
      const Eigen::VectorXd dx = damped.ldlt().solve(-jtr);
      const Eigen::VectorXd r_new = residuals(x + dx);
      if (r_new.squaredNorm() < cost) {
        improved = true;
        const double gain = cost - r_new.squaredNorm();
        x += dx, r = r_new, cost = r.squaredNorm(), lambda = std::max(1e-7, lambda / 3);
        if (gain < 1e-12 * (1.0 + cost)) iteration = 100;  // converged
      } else {
        lambda *= 4;
      }
    }
    if (!improved) break;
  }
  return apply(x);
}

PoseError pose_error(const asset::Asset& asset, const asset::Pose& solved, const asset::Pose& truth,
                     const std::vector<ViewObservations>& views) {
  const std::vector<Eigen::Vector3f> rest_verts = asset::posed_vertices(asset, asset::rest_pose(asset.tree));
  const double diag = asset::bounds(rest_verts).diagonal();
  if (!(diag > 0)) invalid_argument("pose error: the asset's rest bounding box is empty");
  std::vector<bool> deforming(asset.skeleton.joints.size(), false);
  for (size_t v = 0; v < asset.mesh.vertex_count(); ++v)
    for (int i = 0; i < asset.mesh.influences; ++i)
      if (asset.mesh.weights[v][i] > 0) deforming[asset.mesh.joints[v][i]] = true;
  std::vector<bool> observed(asset.skeleton.joints.size(), views.empty());
  for (const ViewObservations& v : views)
    for (const Correspondence& c : v.correspondences) {
      if (c.confidence <= 0 || c.point.triangle >= asset.mesh.triangle_count()) continue;
      for (int k = 0; k < 3; ++k) {
        const uint32_t vertex = asset.mesh.indices[3 * c.point.triangle + k];
        for (int i = 0; i < asset.mesh.influences; ++i)
          if (asset.mesh.weights[vertex][i] > 0) observed[asset.mesh.joints[vertex][i]] = true;
      }
    }
  const auto js = asset::joint_positions(asset, solved), jt = asset::joint_positions(asset, truth);
  PoseError e;
  for (size_t j = 0; j < js.size(); ++j) {
    if (!deforming[j]) continue;
    const double d = (js[j] - jt[j]).cast<double>().norm();
    e.mpjpe_pct += d;
    e.max_joint_pct = std::max(e.max_joint_pct, d);
    ++e.joints;
    if (observed[j]) e.mpjpe_observed_pct += d, ++e.observed_joints;
  }
  if (e.joints) e.mpjpe_pct /= e.joints;
  if (e.observed_joints) e.mpjpe_observed_pct /= e.observed_joints;
  const auto vs = asset::posed_vertices(asset, solved), vt = asset::posed_vertices(asset, truth);
  for (size_t v = 0; v < vs.size(); ++v) e.mean_vertex_pct += (vs[v] - vt[v]).cast<double>().norm();
  if (!vs.empty()) e.mean_vertex_pct /= vs.size();
  e.mpjpe_pct *= 100.0 / diag;
  e.mpjpe_observed_pct *= 100.0 / diag;
  e.max_joint_pct *= 100.0 / diag;
  e.mean_vertex_pct *= 100.0 / diag;
  return e;
}

}  // namespace a3d::solve
