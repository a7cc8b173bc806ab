// End-to-end behaviour of the pose solve on the embedded sample quadruped: ground-truth recovery
// from synthetic correspondences, robustness, per-view root rotation, bad input, cancellation.
#include <cmath>

#include <gtest/gtest.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "render/camera.h"
#include "solve/recovery.h"
#include "solve/solve.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::solve {
namespace {

const asset::Asset& sample() {
  static const asset::Asset a = asset::make_sample_asset();
  return a;
}

render::Framing framing_of(const asset::Asset& a) {
  return render::rest_framing(a);
}

asset::Pose clip_pose(const asset::Asset& a, const char* clip, float t) {
  const asset::AnimationClip* c = asset::find_clip(a, clip);
  EXPECT_NE(c, nullptr) << clip;
  return asset::sample_clip(a, *c, c->start + t * c->duration());
}

SolveOptions recovery_options() {
  SolveOptions o;
  o.free_joints = {"all"};
  o.solve_translation = true;
  return o;
}

struct Recovery {
  SolveResult result;
  PoseError error;
};

Recovery recover(const asset::Pose& target, const SyntheticOptions& synth, const SolveOptions& options,
                 const std::vector<render::Camera>& target_cameras = {}) {
  const asset::Asset& a = sample();
  const render::Framing framing = framing_of(a);
  const auto cams = render::reference_views(8, 256);
  auto views = synthesize_correspondences(a, framing, target_cameras.empty() ? cams : target_cameras,
                                          asset::rest_pose(a.tree), target, synth);
  // The solve always sees the nominal cameras (a misaligned generator is invisible to it).
  for (size_t v = 0; v < views.size(); ++v) views[v].camera = cams[v];
  SolveInput in{&a, framing, views, nullptr};
  Recovery r;
  r.result = solve_pose(in, options);
  r.error = pose_error(a, r.result.pose, target);
  return r;
}

TEST(SolveRecovery, PerfectCorrespondencesRecoverWalkAndSitFrames) {
  for (const auto& [clip, t] : std::vector<std::pair<const char*, float>>{{"walk", 0.3f}, {"sit", 1.0f}}) {
    const asset::Pose target = clip_pose(sample(), clip, t);
    const Recovery r = recover(target, {}, recovery_options());
    SCOPED_TRACE(clip);
    EXPECT_LT(r.error.mpjpe_pct, 0.1);
    EXPECT_LT(r.error.mean_vertex_pct, 0.1);
    EXPECT_LT(r.result.after.rms_px, 0.05);
    EXPECT_GT(r.result.before.rms_px, 3.0);  // the start really is far from the target
    EXPECT_GT(r.result.iterations, 0);
    EXPECT_EQ(r.result.after.count, 400);
  }
}

TEST(SolveRecovery, RobustLossKeepsOutlierRecoveryWithinBound) {
  const asset::Pose target = clip_pose(sample(), "sit", 0.8f);
  SyntheticOptions synth;
  synth.noise_px = 2.0f;
  synth.outlier_fraction = 0.2f;
  synth.seed = 11;
  const Recovery robust = recover(target, synth, recovery_options());
  EXPECT_LT(robust.error.mpjpe_pct, 2.0);
  SolveOptions plain = recovery_options();
  plain.loss = RobustLoss::kNone;
  const Recovery least_squares = recover(target, synth, plain);
  // Without the robust loss the same outliers drag the pose measurably further.
  EXPECT_GT(least_squares.error.mpjpe_pct, 1.5 * robust.error.mpjpe_pct);
}

// Exact correspondences: the first stage's residual shows there is no noise, so the second stage
// drops the priors to their floor and the pull toward rest no longer biases the pose. With 2 px
// noise the estimate finds the noise and keeps the priors.
TEST(SolveNoiseAdaptivePrior, EstimatesTheNoiseAndScalesThePriors) {
  const asset::Pose target = clip_pose(sample(), "sit", 0.6f);
  SolveOptions strong = recovery_options();
  strong.prior_weight = 100;  // strong enough to bias an unadapted exact solve measurably
  SolveOptions fixed = strong;
  fixed.adapt_prior_to_noise = false;
  const Recovery adapted = recover(target, {}, strong);
  const Recovery biased = recover(target, {}, fixed);
  EXPECT_LT(adapted.result.estimated_noise_px, 0.5);
  EXPECT_LT(adapted.result.prior_scale, 0.01);  // σ̂ is the first stage's bias, a fraction of a pixel
  EXPECT_EQ(biased.result.prior_scale, 1.0);
  EXPECT_LT(adapted.error.mpjpe_pct, 0.1);
  EXPECT_GT(biased.error.mpjpe_pct, 3 * adapted.error.mpjpe_pct);

  SyntheticOptions noisy;
  noisy.noise_px = 2.0f;
  noisy.seed = 3;
  const Recovery n = recover(target, noisy, recovery_options());
  EXPECT_GT(n.result.estimated_noise_px, 1.4);
  EXPECT_LT(n.result.estimated_noise_px, 2.6);
  EXPECT_GT(n.result.prior_scale, 0.5);
  EXPECT_LT(n.result.prior_scale, 1.7);
  EXPECT_LT(n.error.mpjpe_pct, 1.0);
}

// The residuals of a fit are smaller than the noise by about sqrt(1 − p/n) (p fitted unknowns,
// n residual dimensions); without the correction σ̂ sits below the true 2 px on every seed.
TEST(SolveNoiseAdaptivePrior, NoiseEstimateIsCorrectedForTheFittedUnknowns) {
  const asset::Pose target = clip_pose(sample(), "walk", 0.6f);
  SolveOptions raw = recovery_options();
  raw.correct_noise_for_fitted_unknowns = false;
  double sum_corrected = 0, sum_raw = 0;
  const int seeds = 6;
  for (int seed = 1; seed <= seeds; ++seed) {
    SyntheticOptions noisy;
    noisy.noise_px = 2.0f;
    noisy.seed = 100 + seed;
    const double corrected = recover(target, noisy, recovery_options()).result.estimated_noise_px;
    const double uncorrected = recover(target, noisy, raw).result.estimated_noise_px;
    SCOPED_TRACE(seed);
    EXPECT_LT(uncorrected, 2.0);
    EXPECT_GT(corrected, 1.02 * uncorrected);  // p/n ≈ 72/800 here: a factor 1.05
    EXPECT_LT(corrected, 1.10 * uncorrected);
    sum_corrected += corrected, sum_raw += uncorrected;
  }
  EXPECT_LT(std::abs(sum_corrected / seeds - 2.0), std::abs(sum_raw / seeds - 2.0));
  EXPECT_NEAR(sum_corrected / seeds, 2.0, 0.1);
}

// The same stopping rule the Adam baseline has: the solve ends at the first accepted step whose
// reprojection rms is at most the requested one, stage 2 included.
TEST(SolveStageStops, StopAtRmsEndsTheSolveOnceTheErrorIsReached) {
  const asset::Pose target = clip_pose(sample(), "walk", 0.3f);
  SolveOptions o = recovery_options();
  o.stop_at_rms_px = 0.1;
  const Recovery stopped = recover(target, {}, o);
  const Recovery full = recover(target, {}, recovery_options());
  EXPECT_TRUE(stopped.result.stopped_at_rms);
  EXPECT_FALSE(full.result.stopped_at_rms);
  EXPECT_LE(stopped.result.after.rms_px, 0.1);
  EXPECT_GT(stopped.result.after.rms_px, full.result.after.rms_px);  // it really stopped before polishing
  EXPECT_LT(stopped.result.iterations, full.result.iterations);
  EXPECT_TRUE(stopped.result.converged);
  EXPECT_NE(stopped.result.termination.find("rms reached 0.1"), std::string::npos) << stopped.result.termination;
}

SolveOptions without_stage_stops(SolveOptions o) {
  o.first_stage_exit_scale = 0;
  o.second_stage_min_scale_change = 1;
  o.min_mean_squared_change_px2 = 0;
  return o;
}

// The stage stops end iterations that cannot change the answer: the solution they return is the
// one the full schedule reaches, for fewer iterations.
TEST(SolveStageStops, ExactDataEndTheFirstStageEarlyWithTheSamePose) {
  const asset::Pose target = clip_pose(sample(), "walk", 0.3f);
  const Recovery stopped = recover(target, {}, recovery_options());
  const Recovery full = recover(target, {}, without_stage_stops(recovery_options()));
  EXPECT_TRUE(stopped.result.first_stage_ended_early);
  EXPECT_FALSE(full.result.first_stage_ended_early);
  EXPECT_TRUE(stopped.result.second_stage_run);
  EXPECT_TRUE(stopped.result.converged) << stopped.result.termination;
  EXPECT_LE(stopped.result.iterations, full.result.iterations);
  EXPECT_LT(stopped.result.after.rms_px, 0.01);
  EXPECT_LT(stopped.error.mpjpe_pct, 0.01);
  EXPECT_LT(pose_error(sample(), stopped.result.pose, full.result.pose).mpjpe_pct, 0.01);
}

TEST(SolveStageStops, NoiseAtTheNominalLevelSkipsTheSecondStageWithTheSamePose) {
  const asset::Pose target = clip_pose(sample(), "sit", 0.6f);
  SyntheticOptions noisy;
  noisy.noise_px = 2.0f;
  noisy.seed = 4;  // σ̂ 1.96 px: well inside the band where the second stage is skipped
  const Recovery skipped = recover(target, noisy, recovery_options());
  const Recovery full = recover(target, noisy, without_stage_stops(recovery_options()));
  ASSERT_GT(skipped.result.estimated_noise_px, 2.0 / std::sqrt(1.25));
  ASSERT_LT(skipped.result.estimated_noise_px, 2.0 * std::sqrt(1.25));
  EXPECT_FALSE(skipped.result.second_stage_run);
  EXPECT_TRUE(full.result.second_stage_run);
  EXPECT_EQ(skipped.result.prior_scale, 1.0);  // the first stage's, which stands
  EXPECT_EQ(skipped.result.stage_s[1], 0.0);
  EXPECT_LT(skipped.result.iterations, full.result.iterations);
  EXPECT_LT(std::abs(skipped.result.after.rms_px - full.result.after.rms_px), 0.01 * full.result.after.rms_px);
  EXPECT_LT(skipped.error.mpjpe_pct, 1.0);
  // The two answers differ by much less than either differs from the truth.
  EXPECT_LT(pose_error(sample(), skipped.result.pose, full.result.pose).mpjpe_pct, 0.5 * full.error.mpjpe_pct);
}

TEST(SolveRecovery, RepresentablePoseKeepsRotationsAndRootTranslationOnly) {
  const asset::Asset& a = sample();
  asset::Pose p = clip_pose(a, "walk", 0.4f);
  int root = -1, child = -1;
  for (size_t j = 0; j < a.skeleton.joints.size(); ++j)
    (a.skeleton.joints[j].parent < 0 ? root : child) = static_cast<int>(j);
  ASSERT_GE(root, 0);
  ASSERT_GE(child, 0);
  const int root_node = a.skeleton.joints[root].node, child_node = a.skeleton.joints[child].node;
  p.local[root_node].translation += Eigen::Vector3f(0.1f, 0, 0);
  p.local[child_node].translation += Eigen::Vector3f(0, 0.2f, 0);
  p.local[child_node].scale = Eigen::Vector3f::Constant(1.5f);
  const asset::Pose r = representable_pose(a, p);
  EXPECT_TRUE(r.local[root_node].translation.isApprox(p.local[root_node].translation));
  EXPECT_TRUE(r.local[child_node].translation.isApprox(a.tree.nodes[child_node].rest.translation));
  EXPECT_TRUE(r.local[child_node].scale.isApprox(a.tree.nodes[child_node].rest.scale));
  for (size_t n = 0; n < p.local.size(); ++n) EXPECT_TRUE(r.local[n].rotation.isApprox(p.local[n].rotation));
  // And the solve reaches it exactly from the rest pose.
  const Recovery rec = recover(r, {}, recovery_options());
  EXPECT_LT(rec.error.mpjpe_pct, 0.1);
}

// The Frog's clips move its bones by translation (17–48 % of the diagonal): dropping them leaves
// the limbs near rest, while the nearest representable pose turns the joints to follow them.
TEST(SolveRecovery, NearestRepresentablePoseFollowsTranslatedBonesWithRotations) {
  const asset::Asset frog = asset::load_asset_file(test::shared_path("assets/quaternius/Frog.glb"));
  for (const char* name : {"FrogArmature|Frog_Jump", "FrogArmature|Frog_Attack"}) {
    SCOPED_TRACE(name);
    const asset::Pose raw = clip_pose(frog, name, 0.5f);
    const asset::Pose dropped = representable_pose(frog, raw), nearest = nearest_representable_pose(frog, raw);
    // Representable: every non-root joint keeps its rest translation and scale.
    for (const auto& joint : frog.skeleton.joints) {
      if (joint.parent < 0) continue;
      EXPECT_TRUE(nearest.local[joint.node].translation.isApprox(frog.tree.nodes[joint.node].rest.translation));
      EXPECT_TRUE(nearest.local[joint.node].scale.isApprox(frog.tree.nodes[joint.node].rest.scale));
    }
    const double dropped_error = pose_error(frog, dropped, raw).mpjpe_pct;
    const double nearest_error = pose_error(frog, nearest, raw).mpjpe_pct;
    EXPECT_GT(dropped_error, 5.0);
    EXPECT_LT(nearest_error, 0.5 * dropped_error);
    std::printf("%s: representable_pose %.2f %%, nearest %.2f %% from the raw frame\n", name, dropped_error, nearest_error);
  }
  // A pose that is already representable is its own nearest one.
  const asset::Pose already = representable_pose(frog, clip_pose(frog, "FrogArmature|Frog_Jump", 0.3f));
  EXPECT_LT(pose_error(frog, nearest_representable_pose(frog, already), already).mpjpe_pct, 1e-3);
}

// Quaternius rigs hang each hoof off its own IK root: a root that 2–3 correspondences see, each
// in one view, can slide along the viewing rays. The benchmark found this frame (Horse walk,
// 20 % outliers) sending a hoof four diagonals away without the translation prior.
TEST(SolveRecovery, TranslationPriorKeepsWeaklySeenIkRootsInPlace) {
  const asset::Asset horse = asset::load_asset_file(test::shared_path("assets/quaternius/Horse.glb"));
  const asset::Pose rest = asset::rest_pose(horse.tree);
  const render::Framing framing = framing_of(horse);
  const asset::AnimationClip* walk = asset::find_clip(horse, "AnimalArmature|Walk");
  ASSERT_NE(walk, nullptr);
  const asset::Pose target = asset::sample_clip(horse, *walk, walk->start + 0.7f * walk->duration());
  SyntheticOptions synth;
  synth.noise_px = 2.0f;
  synth.outlier_fraction = 0.2f;
  synth.seed = 33;
  const auto views = synthesize_correspondences(horse, framing, render::reference_views(8, 256), rest, target, synth);
  const SolveInput in{&horse, framing, views, nullptr};
  SolveOptions unpinned = recovery_options();
  unpinned.translation_prior_weight = 0;
  unpinned.attachment_prior_weight = 0;
  unpinned.prior_weight = 1;
  unpinned.adapt_prior_to_noise = false;
  const PoseError loose = pose_error(horse, solve_pose(in, unpinned).pose, target, views);
  SolveOptions translation_only = recovery_options();
  translation_only.attachment_prior_weight = 0;  // this test is about the translation prior alone
  const PoseError pinned = pose_error(horse, solve_pose(in, translation_only).pose, target, views);
  EXPECT_GT(loose.max_joint_pct, 50.0);
  EXPECT_LT(pinned.max_joint_pct, 20.0);
  EXPECT_LT(pinned.mpjpe_pct, 2.0);
  EXPECT_LE(pinned.observed_joints, pinned.joints);
  EXPECT_GT(pinned.observed_joints, pinned.joints / 2);
}

// A hoof no correspondence sees: the translation prior alone leaves its IK root at rest while the
// leg walks on; the attachment to the leg's lower bone carries it along.
TEST(SolveRecovery, AttachmentCarriesAnUnseenIkHoofWithItsLeg) {
  const asset::Asset horse = asset::load_asset_file(test::shared_path("assets/quaternius/Horse.glb"));
  const asset::Pose rest = asset::rest_pose(horse.tree);
  const render::Framing framing = framing_of(horse);
  const asset::Pose target = representable_pose(horse, clip_pose(horse, "AnimalArmature|Walk", 0.3f));
  SyntheticOptions synth;
  synth.seed = 21;
  auto views = synthesize_correspondences(horse, framing, render::reference_views(8, 256), rest, target, synth);
  const auto& joints = horse.skeleton.joints;
  int ik_root = -1;
  for (size_t j = 0; j < joints.size(); ++j)
    if (joints[j].name == "IKFrontLeg.L") ik_root = static_cast<int>(j);
  ASSERT_GE(ik_root, 0);
  auto under_ik_root = [&](int j) {
    for (; j >= 0; j = joints[j].parent)
      if (j == ik_root) return true;
    return false;
  };
  int dropped = 0;
  for (auto& v : views) {
    std::vector<Correspondence> kept;
    for (const Correspondence& c : v.correspondences) {
      bool on_hoof = false;
      for (int k = 0; k < 3; ++k) {
        const uint32_t vertex = horse.mesh.indices[3 * c.point.triangle + k];
        for (int i = 0; i < horse.mesh.influences; ++i)
          on_hoof |= horse.mesh.weights[vertex][i] > 0 && under_ik_root(horse.mesh.joints[vertex][i]);
      }
      if (on_hoof) ++dropped;
      else kept.push_back(c);
    }
    v.correspondences = std::move(kept);
  }
  const SolveInput in{&horse, framing, views, nullptr};
  SolveOptions detached = recovery_options();
  detached.attachment_prior_weight = 0;
  const double diagonal = asset::bounds(asset::posed_vertices(horse, rest)).diagonal();
  auto hoof_error_pct = [&](const SolveOptions& o) {
    const asset::Pose solved = solve_pose(in, o).pose;
    return 100.0 * (asset::joint_positions(horse, solved)[ik_root] - asset::joint_positions(horse, target)[ik_root]).norm() / diagonal;
  };
  const double moved_pct =
      100.0 * (asset::joint_positions(horse, rest)[ik_root] - asset::joint_positions(horse, target)[ik_root]).norm() / diagonal;
  const double detached_pct = hoof_error_pct(detached), attached_pct = hoof_error_pct(recovery_options());
  EXPECT_GT(dropped, 0);
  EXPECT_GT(moved_pct, 3.0);
  EXPECT_GT(detached_pct, 0.8 * moved_pct);  // left (nearly) at rest
  EXPECT_LT(attached_pct, 1.5);  // measured: moved 8.1 %, detached 8.1 %, attached 0.97 %
}

// kAuto: dense normal equations for a small rig, sparse for a large one.
TEST(SolveOptionsLinearSolver, AutoPicksDenseForSmallAndSparseForLargeRigs) {
  SyntheticOptions synth;
  synth.seed = 3;
  const Recovery small = recover(clip_pose(sample(), "walk", 0.3f), synth, recovery_options());
  EXPECT_EQ(small.result.linear_solver, "DENSE_NORMAL_CHOLESKY");
  const asset::Asset horse = asset::load_asset_file(test::shared_path("assets/quaternius/Horse.glb"));
  const asset::Pose rest = asset::rest_pose(horse.tree);
  const auto views = synthesize_correspondences(horse, framing_of(horse), render::reference_views(8, 256), rest,
                                                representable_pose(horse, clip_pose(horse, "AnimalArmature|Walk", 0.5f)), synth);
  const SolveInput in{&horse, framing_of(horse), views, nullptr};
  EXPECT_EQ(solve_pose(in, recovery_options()).linear_solver, "SPARSE_NORMAL_CHOLESKY");
  SolveOptions forced = recovery_options();
  forced.linear_solver = LinearSolver::kDenseQr;
  EXPECT_EQ(solve_pose(in, forced).linear_solver, "DENSE_QR");
}

TEST(SolveRecovery, NoisyCorrespondencesStayWithinOnePercent) {
  SyntheticOptions synth;
  synth.noise_px = 2.0f;
  synth.seed = 5;
  const Recovery r = recover(clip_pose(sample(), "walk", 0.6f), synth, recovery_options());
  EXPECT_LT(r.error.mpjpe_pct, 1.0);
  EXPECT_GT(r.result.after.rms_px, 1.5);  // the noise stays in the residual: no overfitting
}

// The targets come from cameras a few degrees off the nominal ones, as if the generator's views
// were slightly misaligned. The true pose is the rest pose (straight legs).
TEST(SolveRecovery, PerViewRootRotationAbsorbsCameraMisalignmentWithoutBendingLegs) {
  const asset::Asset& a = sample();
  render::OrbitSpec spec;
  const auto nominal = render::reference_views(8, 256);
  std::vector<render::Camera> misaligned;
  for (int v = 0; v < 8; ++v) {
    spec.azimuths_deg = {std::fmod(180.0f - (135.0f + 45.0f * v) + 720.0f, 360.0f) + (v % 2 ? 2.5f : -2.0f)};
    spec.elevation_deg = v % 3 == 0 ? 1.5f : -1.0f;
    misaligned.push_back(render::orbit_cameras(spec).front());
  }
  const asset::Pose rest = asset::rest_pose(a.tree);
  SolveOptions with_root;
  with_root.free_joints = {"legs"};
  with_root.per_view_root_rotation = true;
  SolveOptions without_root = with_root;
  without_root.per_view_root_rotation = false;
  const Recovery on = recover(rest, {}, with_root, misaligned);
  const Recovery off = recover(rest, {}, without_root, misaligned);

  auto max_leg_bend_deg = [&](const SolveResult& r) {
    double worst = 0;
    for (int j : r.free_joints) {
      const Eigen::Quaternionf rel = a.tree.nodes[a.skeleton.joints[j].node].rest.rotation.conjugate() *
                                     r.joint_rotations[j];
      worst = std::max(worst, 2.0 * std::acos(std::min(1.0f, std::abs(rel.w()))) * 180.0 / M_PI);
    }
    return worst;
  };
  EXPECT_LT(max_leg_bend_deg(on.result), 1.0);
  EXPECT_GT(max_leg_bend_deg(off.result), 2.0 * max_leg_bend_deg(on.result));
  EXPECT_LT(on.result.after.rms_px, 0.5);
  EXPECT_LT(on.result.after.rms_px, 0.5 * off.result.after.rms_px);
  // Every view's rotation is small and of the size of its misalignment (2–3°).
  for (const auto& q : on.result.view_root_rotations) {
    const double deg = 2.0 * std::acos(std::min(1.0f, std::abs(q.w()))) * 180.0 / M_PI;
    EXPECT_GT(deg, 0.5);
    EXPECT_LT(deg, 5.0);
  }
}

SolveInput small_input(std::vector<ViewObservations>& views) {
  const asset::Asset& a = sample();
  views = synthesize_correspondences(a, framing_of(a), render::reference_views(2, 128), asset::rest_pose(a.tree),
                                     clip_pose(a, "walk", 0.2f), {.per_view = 10});
  return SolveInput{&a, framing_of(a), views, nullptr};
}

void expect_invalid(const SolveInput& in, const SolveOptions& o, const std::string& fragment) {
  a3d::test::expect_invalid_argument(fragment, [&] { solve_pose(in, o); });
}

TEST(SolveInputValidation, BadInputGivesClearErrors) {
  std::vector<ViewObservations> views;
  SolveInput in = small_input(views);
  ASSERT_EQ(views[0].correspondences.size(), 10u);
  {
    auto v = views;
    for (auto& view : v) view.correspondences.clear();
    expect_invalid({in.asset, in.framing, v, nullptr}, {}, "no correspondences");
  }
  expect_invalid({in.asset, in.framing, {}, nullptr}, {}, "no views");
  {
    auto v = views;
    v[1].correspondences[3].target.x() = std::nanf("");
    expect_invalid({in.asset, in.framing, v, nullptr}, {}, "view 1 correspondence 3: target pixel");
  }
  {
    auto v = views;
    v[0].correspondences[2].point.b1 = std::nanf("");
    expect_invalid({in.asset, in.framing, v, nullptr}, {}, "view 0 correspondence 2: barycentrics");
  }
  {
    auto v = views;
    v[0].correspondences[4].point.triangle = static_cast<uint32_t>(sample().mesh.triangle_count());
    expect_invalid({in.asset, in.framing, v, nullptr}, {}, "out of range");
  }
  {
    auto v = views;
    v[1].correspondences[0].confidence = -1;
    expect_invalid({in.asset, in.framing, v, nullptr}, {}, "confidence");
  }
  SolveOptions o;
  o.free_joints = {"leg_front_left_1", "wing_7"};
  expect_invalid(in, o, "unknown joint 'wing_7'");
  o.free_joints = {};
  o.loss_scale_px = 0;
  expect_invalid(in, o, "loss scale");
  o = SolveOptions{};
  o.attachment_prior_weight = -1;
  expect_invalid(in, o, "attachment prior weight");
  o = SolveOptions{};
  o.attachment_max_distance = std::nan("");
  expect_invalid(in, o, "attachment distance");
  o = SolveOptions{};
  o.first_stage_prior_scale = 0;
  expect_invalid(in, o, "first-stage prior scale");
  o = SolveOptions{};
  o.first_stage_exit_scale = 2;
  expect_invalid(in, o, "first-stage exit scale");
  o = SolveOptions{};
  o.second_stage_min_scale_change = 0.5;
  expect_invalid(in, o, "second-stage minimum scale change");
  o = SolveOptions{};
  o.min_mean_squared_change_px2 = -1;
  expect_invalid(in, o, "minimum mean squared change");
  o = SolveOptions{};
  o.stop_at_rms_px = -0.5;
  expect_invalid(in, o, "stop_at_rms_px");
  SolveInput no_asset = in;
  no_asset.asset = nullptr;
  expect_invalid(no_asset, {}, "no asset");
}

TEST(SolveControl, ReportsProgressAndStopsWhenCancelled) {
  std::vector<ViewObservations> views;
  const SolveInput in = small_input(views);
  int events = 0;
  const SolveResult r = solve_pose(in, {}, {}, [&](const ProgressEvent& e) {
    EXPECT_EQ(e.stage, "solve");
    EXPECT_TRUE(e.metrics.count("cost"));
    ++events;
  });
  EXPECT_GE(events, r.iterations);

  CancellationToken token;
  a3d::test::expect_error(ErrorCode::kCancelled, "", [&] {
    solve_pose(in, {}, token, [&](const ProgressEvent& e) {
      if (e.step >= 1) token.cancel();
    });
  });
}

TEST(SolveResultShape, PoseRotationsAndStatsAreConsistent) {
  std::vector<ViewObservations> views;
  const SolveInput in = small_input(views);
  const SolveResult r = solve_pose(in);
  ASSERT_EQ(r.joint_rotations.size(), sample().skeleton.joints.size());
  for (size_t j = 0; j < r.joint_rotations.size(); ++j)
    EXPECT_TRUE(r.joint_rotations[j].isApprox(r.pose.local[sample().skeleton.joints[j].node].rotation));
  // The reported final error is the error of the returned pose measured by the asset core's LBS.
  const ResidualStats check = reprojection_stats(sample(), in.framing, views, r.pose);
  EXPECT_NEAR(check.rms_px, r.after.rms_px, 1e-2);
  EXPECT_LT(r.after.rms_px, r.before.rms_px);
  EXPECT_EQ(r.view_root_rotations.size(), views.size());
  EXPECT_FALSE(r.termination.empty());
}

}  // namespace
}  // namespace a3d::solve
