// The only translation unit of the solve room that includes libtorch.
#include "solve/adam_baseline.h"

#include <chrono>
#include <cmath>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "asset/pose.h"
#include "core/clock.h"
#include "core/error.h"
#include "solve/joint_selection.h"
#include "solve/reprojection_cost.h"
#include "solve/solve_rig.h"

namespace a3d::solve {
namespace {

using Clock = std::chrono::steady_clock;

torch::Tensor affine4(const Affine& a) {
  auto t = torch::eye(4, torch::kFloat64);
  auto acc = t.accessor<double, 2>();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) acc[r][c] = a.linear(r, c);
    acc[r][3] = a.translation(r);
  }
  return t;
}

// (J, 4) raw (w, x, y, z) → (J, 4, 4) homogeneous rotations of the normalised quaternions.
torch::Tensor rotation_matrices(const torch::Tensor& raw) {
  const auto q = raw / raw.norm(2, 1, true);
  const auto w = q.select(1, 0), x = q.select(1, 1), y = q.select(1, 2), z = q.select(1, 3);
  const auto zero = torch::zeros_like(w), one = torch::ones_like(w);
  const auto m = torch::stack({1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), zero,
                               2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x), zero,
                               2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y), zero,
                               zero, zero, zero, one},
                              1);
  return m.view({-1, 4, 4});
}

struct ThreadRestore {
  int saved;
  explicit ThreadRestore(int n) : saved(torch::get_num_threads()) { torch::set_num_threads(n); }
  ~ThreadRestore() { torch::set_num_threads(saved); }
};

}  // namespace

AdamResult adam_baseline(const SolveInput& in, const AdamOptions& o) {
  if (!in.asset) invalid_argument("adam baseline: no asset given");
  if (o.max_iterations < 1 || !(o.learning_rate > 0))
    invalid_argument("adam baseline: needs max_iterations ≥ 1 and a positive learning rate");
  const asset::Asset& asset = *in.asset;
  ThreadRestore threads(std::max(1, o.threads));
  torch::NoGradGuard no_grad_setup;
  const asset::Pose base = in.initial ? *in.initial : asset::rest_pose(asset.tree);
  const SolveRig rig(asset, base, resolve_free_joints(asset.skeleton, o.free_joints));
  const auto& free = rig.free_joints();
  const int64_t J = static_cast<int64_t>(free.size());

  // Flatten every correspondence into (point, chain joint, z) triples and per-point view data.
  std::vector<int64_t> tri_point, tri_joint, root_point, root_index;
  std::vector<double> root_weight;
  std::vector<double> tri_z, fixed, targets, cam_rot, cam_t, intr;
  int64_t points = 0;
  for (const ViewObservations& v : in.views) {
    const ViewProjection proj = ViewProjection::from(v.camera, in.framing, 1.0);
    for (const Correspondence& c : v.correspondences) {
      if (!(c.confidence > 0)) continue;
      const PointModel pm = rig.point(c.point);
      for (size_t k = 0; k < pm.chain.size(); ++k) {
        tri_point.push_back(points);
        tri_joint.push_back(pm.chain[k]);
        for (int i = 0; i < 4; ++i) tri_z.push_back(pm.z[k][i]);
      }
      for (const auto& [root, weight] : pm.root_weights) {
        root_point.push_back(points);
        root_index.push_back(root);
        root_weight.push_back(weight);
      }
      for (int i = 0; i < 3; ++i) fixed.push_back(pm.fixed[i]);
      targets.push_back(c.target.x());
      targets.push_back(c.target.y());
      for (int r = 0; r < 3; ++r)
        for (int col = 0; col < 3; ++col) cam_rot.push_back(proj.rotation(r, col));
      for (int i = 0; i < 3; ++i) cam_t.push_back(proj.translation[i]);
      intr.insert(intr.end(), {proj.fx, proj.fy, proj.cx, proj.cy});
      ++points;
    }
  }
  if (points == 0) invalid_argument("adam baseline: no correspondences with positive confidence");
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const auto i64 = torch::TensorOptions().dtype(torch::kInt64);
  const int64_t T = static_cast<int64_t>(tri_point.size());
  const auto t_point = torch::from_blob(tri_point.data(), {T}, i64).clone();
  const auto t_joint = torch::from_blob(tri_joint.data(), {T}, i64).clone();
  const auto t_z = torch::from_blob(tri_z.data(), {T, 4, 1}, f64).clone();
  const int64_t R = static_cast<int64_t>(root_point.size());
  const auto t_root_point = torch::from_blob(root_point.data(), {R}, i64).clone();
  const auto t_root_index = torch::from_blob(root_index.data(), {R}, i64).clone();
  const auto t_root_weight = torch::from_blob(root_weight.data(), {R, 1}, f64).clone();
  const auto t_fixed = torch::from_blob(fixed.data(), {points, 3}, f64).clone();
  const auto t_target = torch::from_blob(targets.data(), {points, 2}, f64).clone();
  const auto t_rot = torch::from_blob(cam_rot.data(), {points, 3, 3}, f64).clone();
  const auto t_cam = torch::from_blob(cam_t.data(), {points, 3}, f64).clone();
  const auto t_intr = torch::from_blob(intr.data(), {points, 4}, f64).clone();
  std::vector<torch::Tensor> pre;
  for (const auto& f : free) pre.push_back(affine4(f.pre));

  auto quats = torch::zeros({J, 4}, f64);
  for (int64_t c = 0; c < J; ++c) {
    const auto& q = free[c].initial;
    quats[c][0] = q.w(), quats[c][1] = q.x(), quats[c][2] = q.y(), quats[c][3] = q.z();
  }
  quats.set_requires_grad(true);
  const int64_t roots = static_cast<int64_t>(rig.roots().size());
  auto translation = torch::zeros({roots, 3}, f64).set_requires_grad(o.solve_translation);
  std::vector<torch::Tensor> params{quats};
  if (o.solve_translation) params.push_back(translation);
  torch::optim::Adam adam(params, torch::optim::AdamOptions(o.learning_rate));

  const double s = in.framing.scale;
  const auto offset = torch::tensor({static_cast<double>(in.framing.offset.x()), static_cast<double>(in.framing.offset.y()),
                                     static_cast<double>(in.framing.offset.z())},
                                    f64);

  auto squared_errors = [&]() {
    const auto rot = rotation_matrices(quats);
    std::vector<torch::Tensor> frames(J);
    for (int64_t c = 0; c < J; ++c) {
      const int parent = free[c].parent;
      const auto b = parent >= 0 ? torch::matmul(frames[parent], pre[c]) : pre[c];
      frames[c] = torch::matmul(b, rot[c]);
    }
    const auto stacked = torch::stack(frames).narrow(1, 0, 3);       // (J, 3, 4)
    const auto moved = torch::bmm(stacked.index_select(0, t_joint), t_z).squeeze(2);  // (T, 3)
    auto world = t_fixed.index_add(0, t_point, moved);
    if (o.solve_translation)
      world = world.index_add(0, t_root_point, translation.index_select(0, t_root_index) * t_root_weight);
    const auto framed = s * world + offset;
    const auto cam = torch::bmm(t_rot, framed.unsqueeze(2)).squeeze(2) + t_cam;
    const auto depth = -cam.select(1, 2);
    const auto u = t_intr.select(1, 2) + t_intr.select(1, 0) * cam.select(1, 0) / depth;
    const auto v = t_intr.select(1, 3) - t_intr.select(1, 1) * cam.select(1, 1) / depth;
    return (torch::stack({u, v}, 1) - t_target).pow(2);  // (P, 2)
  };

  AdamResult r;
  const auto t0 = Clock::now();
  const double cpu0 = process_cpu_seconds();
  {
    torch::AutoGradMode grad(true);
    double best = std::numeric_limits<double>::infinity();
    torch::Tensor best_quats = quats.detach().clone(), best_translation = translation.detach().clone();
    for (int it = 0; it < o.max_iterations; ++it) {
      adam.zero_grad();
      const auto sq = squared_errors();
      const auto loss = sq.mean();  // the reference's mse_loss (mean over views, points, coordinates)
      const double rms = std::sqrt(2.0 * loss.item<double>());
      if (it == 0) r.initial_rms_px = rms;
      if (!std::isfinite(rms)) break;
      if (rms < best) {
        best = rms;
        best_quats = quats.detach().clone();
        best_translation = translation.detach().clone();
      }
      r.final_rms_px = rms;
      r.iterations = it;
      const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
      if (o.stop_at_rms_px > 0 && rms <= o.stop_at_rms_px) {
        r.reached_target = true;
        r.time_to_target_s = elapsed;
        r.cpu_time_to_target_s = process_cpu_seconds() - cpu0;
        break;
      }
      if (elapsed > o.max_time_s) break;
      loss.backward();
      adam.step();
    }
    r.best_rms_px = best;
    std::vector<Eigen::Quaterniond> q(J);
    auto acc = best_quats.accessor<double, 2>();
    for (int64_t c = 0; c < J; ++c) q[c] = Eigen::Quaterniond(acc[c][0], acc[c][1], acc[c][2], acc[c][3]).normalized();
    auto ta = best_translation.accessor<double, 2>();
    std::vector<Eigen::Vector3d> t;
    for (int64_t k = 0; k < roots; ++k) t.emplace_back(ta[k][0], ta[k][1], ta[k][2]);
    r.pose = rig.pose(q, t);
  }
  r.time_s = std::chrono::duration<double>(Clock::now() - t0).count();
  r.cpu_time_s = process_cpu_seconds() - cpu0;
  spdlog::info("adam baseline: {} iterations, rms {:.3f} → {:.3f} px (best {:.3f}), {:.1f} ms{}", r.iterations,
               r.initial_rms_px, r.final_rms_px, r.best_rms_px, 1e3 * r.time_s,
               r.reached_target ? fmt::format(", target reached at {:.1f} ms", 1e3 * r.time_to_target_s) : "");
  return r;
}

}  // namespace a3d::solve
