// The solver's reduced kinematics and analytic Jacobians against the asset core's LBS and finite
// differences.
#include <array>
#include <random>

#include <gtest/gtest.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "render/camera.h"
#include "solve/joint_selection.h"
#include "solve/reprojection_cost.h"
#include "solve/solve_rig.h"
#include "support/test_support.h"

namespace a3d::solve {
namespace {

const asset::Asset& sample() {
  static const asset::Asset a = asset::make_sample_asset();
  return a;
}

Eigen::Quaterniond random_rotation(std::mt19937& rng, double max_angle) {
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Vector3d axis(u(rng), u(rng), u(rng));
  return Eigen::Quaterniond(Eigen::AngleAxisd(max_angle * u(rng), axis.normalized()));
}

TEST(SolveRig, PointMatchesLinearBlendSkinningUnderAnyPose) {
  const asset::Asset& a = sample();
  const auto* walk = asset::find_clip(a, "walk");
  ASSERT_NE(walk, nullptr);
  const asset::Pose base = asset::sample_clip(a, *walk, 0.3f);  // not the rest pose: T/S kept
  const std::vector<int> free = resolve_free_joints(a.skeleton, {"legs", "tail"});
  const SolveRig rig(a, base, free);
  std::mt19937 rng(3);
  std::vector<Eigen::Quaterniond> q;
  for (size_t c = 0; c < rig.free_joints().size(); ++c) q.push_back(random_rotation(rng, 0.8));
  const Eigen::Vector3d shift(0.1, -0.2, 0.05);
  ASSERT_EQ(rig.roots().size(), 1u);
  const asset::Pose posed = rig.pose(q, {shift});
  const auto verts = asset::posed_vertices(a, posed);
  PointScratch scratch;
  std::uniform_int_distribution<uint32_t> tri(0, static_cast<uint32_t>(a.mesh.triangle_count() - 1));
  for (int i = 0; i < 200; ++i) {
    const asset::SurfacePoint sp{tri(rng), 0.2f, 0.3f};
    const PointModel pm = rig.point(sp);
    std::vector<Eigen::Quaterniond> chain_q;
    for (int c : pm.chain) chain_q.push_back(q[c]);
    const Eigen::Vector3d x = evaluate_point(pm, rig, chain_q.data(), false, scratch) + shift;
    const uint32_t* t = &a.mesh.indices[3 * sp.triangle];
    const Eigen::Vector3f expected = 0.5f * verts[t[0]] + 0.2f * verts[t[1]] + 0.3f * verts[t[2]];
    EXPECT_NEAR((x.cast<float>() - expected).norm(), 0.0f, 1e-4f) << "triangle " << sp.triangle;
  }
}

TEST(ViewProjection, MatchesCameraProject) {
  const auto cams = render::reference_views(8, 256);
  render::Framing framing;
  framing.scale = 0.7f;
  framing.offset = {0.1f, -0.2f, 0.05f};
  for (const auto& cam : cams) {
    const ViewProjection vp = ViewProjection::from(cam, framing, 0.1);
    for (const Eigen::Vector3f p : {Eigen::Vector3f(0.1f, 0.2f, 0.3f), Eigen::Vector3f(-0.4f, 0.5f, -0.1f)}) {
      Eigen::Vector2d px;
      ASSERT_TRUE(vp.project(p.cast<double>(), nullptr, &px));
      EXPECT_NEAR((px.cast<float>() - cam.project(framing.apply(p))).norm(), 0.0f, 2e-3f);
    }
  }
}

// Central differences over the ambient parameters, through the same Evaluate (which normalises
// quaternions), against the analytic Jacobian.
TEST(ReprojectionCost, AnalyticJacobianMatchesFiniteDifferences) {
  const asset::Asset& a = sample();
  const SolveRig rig(a, asset::rest_pose(a.tree), resolve_free_joints(a.skeleton, {"all"}));
  const auto cam = render::reference_views(8, 256)[2];
  const render::Framing framing = render::rest_framing(a);
  const ViewProjection vp = ViewProjection::from(cam, framing, 0.3);
  std::mt19937 rng(7);
  std::uniform_int_distribution<uint32_t> tri(0, static_cast<uint32_t>(a.mesh.triangle_count() - 1));
  int checked = 0;
  for (int trial = 0; trial < 20; ++trial) {
    PointModel pm = rig.point({tri(rng), 0.25f, 0.35f});
    if (pm.chain.size() < 2) continue;
    const size_t n = pm.chain.size();
    ReprojectionCost cost(&rig, pm, &vp, {120.0, 130.0}, 0.8, true, true);
    std::vector<std::vector<double>> params;
    for (size_t k = 0; k < n; ++k) {
      const Eigen::Quaterniond q = random_rotation(rng, 0.5);
      params.push_back({q.x(), q.y(), q.z(), q.w()});
    }
    params.push_back({0.2, -0.1, 0.3});
    params.push_back({0.01, 0.02, -0.03});
    std::vector<double*> ptrs;
    for (auto& p : params) ptrs.push_back(p.data());
    std::vector<std::vector<double>> jac(params.size());
    std::vector<double*> jptrs;
    for (size_t b = 0; b < params.size(); ++b) {
      jac[b].resize(2 * params[b].size());
      jptrs.push_back(jac[b].data());
    }
    double r[2];
    ASSERT_TRUE(cost.Evaluate(ptrs.data(), r, jptrs.data()));
    for (size_t b = 0; b < params.size(); ++b) {
      for (size_t i = 0; i < params[b].size(); ++i) {
        const double h = 1e-6, saved = params[b][i];
        double rp[2], rm[2];
        params[b][i] = saved + h;
        ASSERT_TRUE(cost.Evaluate(ptrs.data(), rp, nullptr));
        params[b][i] = saved - h;
        ASSERT_TRUE(cost.Evaluate(ptrs.data(), rm, nullptr));
        params[b][i] = saved;
        for (int row = 0; row < 2; ++row) {
          const double numeric = (rp[row] - rm[row]) / (2 * h);
          const double analytic = jac[b][row * params[b].size() + i];
          EXPECT_NEAR(analytic, numeric, 1e-4 * (1 + std::abs(numeric))) << "block " << b << " coord " << i;
        }
      }
    }
    ++checked;
  }
  EXPECT_GE(checked, 5);
}

// The solve evaluates every residual from joint frames shared per evaluation point; they must
// give exactly what the per-block chain evaluation gives.
TEST(ReprojectionCost, SharedJointFramesMatchPerBlockKinematics) {
  const asset::Asset& a = sample();
  const SolveRig rig(a, asset::rest_pose(a.tree), resolve_free_joints(a.skeleton, {"all"}));
  const render::Framing framing = render::rest_framing(a);
  const ViewProjection vp = ViewProjection::from(render::reference_views(8, 256)[1], framing, 0.3);
  std::mt19937 rng(11);
  std::vector<std::array<double, 4>> quats;
  std::vector<const double*> quat_ptrs;
  for (size_t c = 0; c < rig.free_joints().size(); ++c) {
    const Eigen::Quaterniond q = random_rotation(rng, 0.4);
    quats.push_back({q.x(), q.y(), q.z(), q.w()});
  }
  for (const auto& q : quats) quat_ptrs.push_back(q.data());
  JointFrames frames;
  frames.update(rig, quat_ptrs.data());
  std::uniform_int_distribution<uint32_t> tri(0, static_cast<uint32_t>(a.mesh.triangle_count() - 1));
  int checked = 0;
  for (int trial = 0; trial < 30; ++trial) {
    const PointModel pm = rig.point({tri(rng), 0.3f, 0.2f});
    if (pm.chain.empty()) continue;
    const ReprojectionCost own(&rig, pm, &vp, {100.0, 90.0}, 1.0, false, true);
    const ReprojectionCost shared(&rig, pm, &vp, {100.0, 90.0}, 1.0, false, true, &frames);
    std::vector<std::vector<double>> params;
    for (int c : pm.chain) params.push_back({quats[c].begin(), quats[c].end()});
    for (size_t r = 0; r < pm.root_weights.size(); ++r) params.push_back({0.01, -0.02, 0.005});
    std::vector<double*> ptrs;
    for (auto& p : params) ptrs.push_back(p.data());
    std::vector<std::vector<double>> j1(params.size()), j2(params.size());
    std::vector<double*> p1, p2;
    for (size_t b = 0; b < params.size(); ++b) {
      j1[b].resize(2 * params[b].size()), j2[b].resize(2 * params[b].size());
      p1.push_back(j1[b].data()), p2.push_back(j2[b].data());
    }
    double r1[2], r2[2];
    ASSERT_TRUE(own.Evaluate(ptrs.data(), r1, p1.data()));
    ASSERT_TRUE(shared.Evaluate(ptrs.data(), r2, p2.data()));
    EXPECT_NEAR(r1[0], r2[0], 1e-9);
    EXPECT_NEAR(r1[1], r2[1], 1e-9);
    for (size_t b = 0; b < params.size(); ++b)
      for (size_t i = 0; i < j1[b].size(); ++i) EXPECT_NEAR(j1[b][i], j2[b][i], 1e-8 * (1 + std::abs(j1[b][i])));
    ++checked;
  }
  EXPECT_GE(checked, 10);
}

// Quaternius' hooves hang off IK roots: each must be attached to its own leg's lower bone, and
// the attachment residual's Jacobian must match finite differences (frames refreshed per probe).
TEST(AttachmentCost, FindsTheLegsOfIkRootsAndHasExactJacobians) {
  const asset::Asset horse = asset::load_asset_file(test::shared_path("assets/quaternius/Horse.glb"));
  const asset::Pose rest = asset::rest_pose(horse.tree);
  const SolveRig rig(horse, rest, resolve_free_joints(horse.skeleton, {"all"}));
  const double diagonal = asset::bounds(asset::posed_vertices(horse, rest)).diagonal();
  const auto attachments = rig.root_attachments(0.25 * diagonal);
  ASSERT_EQ(attachments.size(), 4u);
  const auto& joints = horse.skeleton.joints;
  for (const auto& at : attachments) {
    const std::string root = joints[rig.roots()[at.root]].name, limb = joints[at.limb_joint].name;
    const std::string expected = root.find("Front") != std::string::npos ? "FrontLowerLeg" : "BackLowerLeg";
    EXPECT_EQ(limb, expected + root.substr(root.size() - 2)) << root;
  }
  std::mt19937 rng(5);
  std::vector<std::vector<double>> quats;
  for (size_t c = 0; c < rig.free_joints().size(); ++c) {
    const Eigen::Quaterniond q = random_rotation(rng, 0.3);
    quats.push_back({q.x(), q.y(), q.z(), q.w()});
  }
  std::vector<std::vector<double>> translations(rig.roots().size(), {0.01, 0.0, -0.02});
  std::vector<const double*> quat_ptrs;
  for (const auto& q : quats) quat_ptrs.push_back(q.data());
  JointFrames frames;
  frames.update(rig, quat_ptrs.data());
  const AttachmentCost cost(attachments[0], &frames, 7.0, 2.0, true);
  ASSERT_FALSE(cost.quaternion_blocks().empty());
  ASSERT_EQ(cost.translation_blocks().size(), 2u);  // the body's root and the IK root
  std::vector<double*> ptrs;
  for (int c : cost.quaternion_blocks()) ptrs.push_back(quats[c].data());
  for (int r : cost.translation_blocks()) ptrs.push_back(translations[r].data());
  std::vector<std::vector<double>> jac(ptrs.size());
  std::vector<double*> jptrs;
  for (size_t b = 0; b < ptrs.size(); ++b) {
    jac[b].resize(3 * (b < cost.quaternion_blocks().size() ? 4 : 3));
    jptrs.push_back(jac[b].data());
  }
  double r[3];
  ASSERT_TRUE(cost.Evaluate(ptrs.data(), r, jptrs.data()));
  for (size_t b = 0; b < ptrs.size(); ++b) {
    const size_t size = jac[b].size() / 3;
    for (size_t i = 0; i < size; ++i) {
      const double h = 1e-6, saved = ptrs[b][i];
      double rp[3], rm[3];
      ptrs[b][i] = saved + h;
      frames.update(rig, quat_ptrs.data());
      ASSERT_TRUE(cost.Evaluate(ptrs.data(), rp, nullptr));
      ptrs[b][i] = saved - h;
      frames.update(rig, quat_ptrs.data());
      ASSERT_TRUE(cost.Evaluate(ptrs.data(), rm, nullptr));
      ptrs[b][i] = saved;
      frames.update(rig, quat_ptrs.data());
      for (int row = 0; row < 3; ++row) {
        const double numeric = (rp[row] - rm[row]) / (2 * h);
        EXPECT_NEAR(jac[b][row * size + i], numeric, 1e-4 * (1 + std::abs(numeric))) << "block " << b << " coord " << i;
      }
    }
  }
}

TEST(JointSelection, GroupsAndNames) {
  const asset::Asset& a = sample();
  const auto legs = resolve_free_joints(a.skeleton, {"legs"});
  EXPECT_EQ(legs.size(), 12u);
  for (int j : legs) EXPECT_EQ(a.skeleton.joints[j].name.rfind("leg_", 0), 0u) << a.skeleton.joints[j].name;
  const auto def = resolve_free_joints(a.skeleton, {});
  EXPECT_EQ(def.size(), a.skeleton.joints.size() - 1);
  EXPECT_EQ(resolve_free_joints(a.skeleton, {"head"}).size(), 3u);  // neck_1, neck_2, head
  EXPECT_EQ(resolve_free_joints(a.skeleton, {"tail_3", "tail_3"}).size(), 1u);
}

}  // namespace
}  // namespace a3d::solve
