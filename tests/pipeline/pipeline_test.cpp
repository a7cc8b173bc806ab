// The target-image mode end to end on the embedded sample: the targets are renders of the sample in
// a frame of its own "walk" clip, matched by the classical matcher (not by projected ground truth),
// so the recovered pose can be compared with the true one. The "sit" frame is a large articulation
// (9.8 % from rest) that the single-pass tail left halfway (4.96 %); the refined tail, with the
// roots' translations, recovers it.
#include <gtest/gtest.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "job_progress.h"
#include "pipeline/target_mode.h"
#include "pipeline/evaluation.h"
#include "pipeline/job.h"
#include "support/expect_error.h"
#include "support/test_support.h"

namespace a3d::pipeline {
namespace {

class PipelineTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    asset_ = new asset::Asset(asset::make_sample_asset());
    renderer_ = render::Renderer::create().release();
  }
  static void TearDownTestSuite() {
    delete renderer_;
    delete asset_;
  }
  static asset::Asset* asset_;
  static render::Renderer* renderer_;
};
asset::Asset* PipelineTest::asset_ = nullptr;
render::Renderer* PipelineTest::renderer_ = nullptr;

// The job on targets rendered from the sample's walk at 0.25 (well away from rest: 3.2 % MPJPE),
// checked to report its four stages in order with a job fraction that grows to 1.
ArticulateResult articulate_walk_frame(render::Renderer& renderer, const asset::Asset& asset,
                                       const ArticulateOptions& options) {
  const auto targets = render_clip_targets(renderer, asset, "walk", 0.25f, options);
  test::JobProgress progress;
  auto result = articulate_to_targets(renderer, asset, targets, options, {}, {}, progress.callback());
  EXPECT_EQ(progress.stages, (std::vector<std::string>{"render", "keypoints", "solve", "refine", "save"}));
  EXPECT_TRUE(progress.monotonic);
  EXPECT_DOUBLE_EQ(progress.last_fraction, 1.0);
  return result;
}

// What a recovery of that frame must achieve.
void expect_walk_frame_recovered(const asset::Asset& asset, const ArticulateResult& result) {
  const asset::Pose truth = clip_pose(asset, "walk", 0.25f);
  const PoseError rest_error = pose_error(asset, asset::rest_pose(asset.tree), truth);
  const PoseError error = pose_error(asset, result.pose, truth);
  // The frame is well away from rest; the solve must remove most of that distance.
  EXPECT_GT(rest_error.mpjpe_percent, 2.5);
  EXPECT_LT(error.mpjpe_percent, 0.8) << "rest pose was " << rest_error.mpjpe_percent << " %";
  EXPECT_LT(error.mpjpe_percent, 0.3 * rest_error.mpjpe_percent);
  EXPECT_LT(error.vertex_percent, 0.8);
  EXPECT_LT(result.solve.after.median_px, 3.0);
}

TEST_F(PipelineTest, RecoversAWalkFrameFromRenderedTargets) {
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  const auto result = articulate_walk_frame(*renderer_, *asset_, options);
  EXPECT_EQ(result.correspondences.method, keypoints::Method::kClassical);
  EXPECT_GT(result.correspondences.total_pairs(), 8u * 30u);

  expect_walk_frame_recovered(*asset_, result);

  // The output is the same rigged asset, posed: it reloads with the same skeleton and its pose.
  const asset::Asset reloaded = asset::load_asset_bytes(result.glb, "posed.glb");
  ASSERT_EQ(reloaded.skeleton.joints.size(), asset_->skeleton.joints.size());
  ASSERT_EQ(reloaded.mesh.vertex_count(), asset_->mesh.vertex_count());
  const auto posed = asset::posed_vertices(reloaded, asset::rest_pose(reloaded.tree));
  const auto expected = asset::posed_vertices(*asset_, result.pose);
  const float diagonal = asset::bounds(expected).diagonal();
  for (size_t i = 0; i < posed.size(); i += 17) ASSERT_LT((posed[i] - expected[i]).norm(), 1e-4f * diagonal);
  EXPECT_NE(asset::find_clip(reloaded, "articulate3d"), nullptr);

  EXPECT_EQ(result.contact_sheet.cols, 3 * options.image_size);
  EXPECT_EQ(result.contact_sheet.rows, options.views * options.image_size);
  EXPECT_EQ(result.joint_rotations.size(), asset_->skeleton.joints.size());
}

TEST_F(PipelineTest, PoseGuidedRematchingKeepsTheWalkFrameRecovery) {
  // The optional solve → predict → re-match → solve wiring (off by default: on the keypoint
  // benchmark's pairs it puts more views on target but the second pose is not better,
  // benchmarks/keypoints/REPORT.md). Here it must keep the recovery of the default job.
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  options.rematch.enabled = true;
  const auto result = articulate_walk_frame(*renderer_, *asset_, options);
  bool rematched = false;
  for (const auto& t : result.timings) rematched |= t.stage == "rematch";
  EXPECT_TRUE(rematched);
  EXPECT_GT(result.correspondences.total_pairs(), 8u * 30u);

  expect_walk_frame_recovered(*asset_, result);
  // The reported error is over the re-matched set the second solve used, from the rest pose.
  EXPECT_GT(result.solve.before.median_px, result.solve.after.median_px);
}

TEST_F(PipelineTest, RefinementRoundsAreReportedAndTheChosenOneIsHeld) {
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  const auto result = articulate_walk_frame(*renderer_, *asset_, options);
  ASSERT_GE(result.rounds.size(), 2u) << "the first solve and at least one refinement round";
  // The main chain, then those from the rolled starts (two at most), each numbered from its start.
  ASSERT_LE(result.rounds.size(), 3 * static_cast<size_t>(options.refine.max_rounds) + 1);
  EXPECT_TRUE(result.rounds[0].start.empty());
  for (size_t i = 0, chain_from = 0; i < result.rounds.size(); ++i) {
    if (i > 0 && result.rounds[i].start != result.rounds[i - 1].start) chain_from = i - 1;
    EXPECT_EQ(result.rounds[i].round, static_cast<int>(i - chain_from));
    EXPECT_GT(result.rounds[i].silhouette_iou, 0.5);
    EXPECT_LE(result.rounds[i].silhouette_iou, 1.0);
  }
  ASSERT_GE(result.chosen_round, 0);
  ASSERT_LT(result.chosen_round, static_cast<int>(result.rounds.size()));
  // The chosen round is the one whose pose explains all rounds' matches best.
  for (const auto& r : result.rounds) EXPECT_GE(r.evidence_cost, result.rounds[result.chosen_round].evidence_cost);
  EXPECT_GT(result.rounds[result.chosen_round].evidence_cost, 0);
}

TEST_F(PipelineTest, RecoversTheSitFrameAllTheWay) {
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  const auto targets = render_clip_targets(*renderer_, *asset_, "sit", 1.0f, options);
  const auto result = articulate_to_targets(*renderer_, *asset_, targets, options);
  const asset::Pose truth = clip_pose(*asset_, "sit", 1.0f);
  const PoseError rest_error = pose_error(*asset_, asset::rest_pose(asset_->tree), truth);
  const PoseError error = pose_error(*asset_, result.pose, truth);
  EXPECT_GT(rest_error.mpjpe_percent, 9.0);
  EXPECT_LT(error.mpjpe_percent, 1.0) << "rest pose was " << rest_error.mpjpe_percent << " %";
  EXPECT_LT(error.vertex_percent, 1.0);
}

// A body turned onto its side: the root's rotation is solved (the default free joints include
// the root), so the rounds follow the turn. The target is the walk frame turned 80° about the
// body's long axis and 20° about the vertical, lying on the floor.
TEST_F(PipelineTest, RecoversABodyTurnedOntoItsSide) {
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  const asset::Pose walk = clip_pose(*asset_, "walk", 0.25f);
  const asset::Bounds rest_bounds = asset::bounds(asset::posed_vertices(*asset_, asset::rest_pose(asset_->tree)));
  const Eigen::Vector3f size = rest_bounds.size();
  const Eigen::Vector3f long_axis = size.x() >= size.z() ? Eigen::Vector3f::UnitX() : Eigen::Vector3f::UnitZ();
  const asset::Pose truth = asset::turned_on_floor(
      *asset_, walk,
      Eigen::Quaternionf(Eigen::AngleAxisf(0.35f, Eigen::Vector3f::UnitY()) * Eigen::AngleAxisf(1.4f, long_axis)));

  const auto targets = render_pose_targets(*renderer_, *asset_, truth, options);
  const PoseError rest_error = pose_error(*asset_, asset::rest_pose(asset_->tree), truth);
  const auto result = articulate_to_targets(*renderer_, *asset_, targets, options);
  EXPECT_GT(rest_error.mpjpe_percent, 19.0);
  EXPECT_LT(pose_error(*asset_, result.pose, truth).mpjpe_percent, 3.0)
      << "rest pose was " << rest_error.mpjpe_percent << " %";
}

// A quadruped that fell over (ShibaInu's Death at half its length, 34 % from rest): its renders
// match the upright rest renders so poorly that no chain from upright gets its silhouette right,
// and the refinement also starts from the rest pose rolled onto each side
// (RefineOptions::rolled_starts); a round of such a chain is kept. The clip frame is only the
// target, never a start.
TEST_F(PipelineTest, AFallenBodyIsRecoveredFromARolledStart) {
  const asset::Asset shiba = asset::load_asset_file(test::shared_path("assets/quaternius/ShibaInu.glb"));
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  const std::string clip = "AnimalArmature|Death";
  const float time = 0.781f;
  const auto targets = render_clip_targets(*renderer_, shiba, clip, time, options);
  const ClipReferences references = clip_references(shiba, clip_pose(shiba, clip, time));
  const auto result = articulate_to_targets(*renderer_, shiba, targets, options);
  const ClipErrors errors = clip_errors(shiba, result.pose, references);
  ASSERT_GE(result.chosen_round, 0);
  const RefineRound& kept = result.rounds.at(static_cast<size_t>(result.chosen_round));
  EXPECT_NE(kept.start.find("rolled"), std::string::npos) << "kept round " << kept.round << " of the main chain";
  EXPECT_GT(errors.rest_nearest.mpjpe_percent, 30.0);
  EXPECT_LT(errors.nearest.mpjpe_percent, 7.0);

  options.refine.rolled_starts = false;
  const auto upright = articulate_to_targets(*renderer_, shiba, targets, options);
  EXPECT_GT(clip_errors(shiba, upright.pose, references).nearest.mpjpe_percent, 2.0 * errors.nearest.mpjpe_percent)
      << "the rolled start is what recovers it";
}

// The benchmark's tear measure: 0 at rest and under a rigid motion, small for a clip frame (the
// sample's skinning stretches little), large where one joint is pulled away from its parent.
TEST_F(PipelineTest, EdgeStretchMeasuresTearing) {
  const asset::Pose rest = asset::rest_pose(asset_->tree);
  EXPECT_NEAR(max_edge_stretch_percent(*asset_, rest), 0.0, 1e-4);
  Eigen::Isometry3f motion = Eigen::Isometry3f::Identity();
  motion.translate(Eigen::Vector3f(0.3f, 0.1f, -0.2f)).rotate(Eigen::AngleAxisf(1.0f, Eigen::Vector3f::UnitY()));
  EXPECT_LT(max_edge_stretch_percent(*asset_, asset::moved_rigidly(*asset_, rest, motion)), 1e-3);
  const double walk = max_edge_stretch_percent(*asset_, clip_pose(*asset_, "walk", 0.25f));
  EXPECT_LT(walk, 2.0);
  asset::Pose torn = rest;
  const auto& joint = asset_->skeleton.joints.back();
  const float diagonal = asset::bounds(asset::posed_vertices(*asset_, rest)).diagonal();
  torn.local[static_cast<size_t>(joint.node)].translation += Eigen::Vector3f(diagonal, 0, 0);
  EXPECT_GT(max_edge_stretch_percent(*asset_, torn), 10.0) << "joint " << joint.name << " pulled a diagonal away";
}

TEST_F(PipelineTest, NoRefinementRoundsIsTheSinglePassTail) {
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  options.refine.max_rounds = 0;
  const auto targets = render_clip_targets(*renderer_, *asset_, "walk", 0.25f, options);
  const auto result = articulate_to_targets(*renderer_, *asset_, targets, options);
  ASSERT_EQ(result.rounds.size(), 1u);
  EXPECT_EQ(result.chosen_round, 0);
  expect_walk_frame_recovered(*asset_, result);
}

TEST_F(PipelineTest, CancelBetweenRefinementRoundsStopsTheJob) {
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  const auto targets = render_clip_targets(*renderer_, *asset_, "walk", 0.25f, options);
  CancellationToken cancel;
  std::vector<std::string> stages;
  const ProgressFn progress = [&](const ProgressEvent& e) {
    stages.push_back(e.stage);
    if (e.stage == "refine") cancel.cancel();
  };
  test::expect_error(ErrorCode::kCancelled, "",
                     [&] { articulate_to_targets(*renderer_, *asset_, targets, options, {}, cancel, progress); });
  ASSERT_FALSE(stages.empty());
  EXPECT_EQ(stages.back(), "refine") << "the job must stop in the refinement, before saving";
}

TEST_F(PipelineTest, AnnealingThatWouldDropEveryPairKeepsThePreviousRound) {
  // A solve whose last scale is far below what the correspondences can meet: the old tail failed
  // with "no correspondences with positive confidence"; now the previous round's pose stands.
  ArticulateOptions options;
  options.keypoints.method = keypoints::Method::kClassical;
  options.refine.max_rounds = 0;
  const auto targets = render_clip_targets(*renderer_, *asset_, "walk", 0.25f, options);
  const auto result = articulate_to_targets(*renderer_, *asset_, targets, options);
  const auto cameras = job_cameras(options);
  const solve::SolveInput input = detail::solve_input(*asset_, result.framing, cameras, result.correspondences.views);
  std::string note;
  const auto first = detail::solve_annealed(input, {32.0}, options.solve, {}, [](double, const ProgressEvent&) {});
  const auto annealed = detail::solve_annealed(input, {32.0, 1e-6}, options.solve, {},
                                               [](double, const ProgressEvent&) {}, &note);
  EXPECT_NE(note.find("annealing stopped before the 1e-06 px round"), std::string::npos) << note;
  EXPECT_NE(note.find("kept the 32 px round's pose"), std::string::npos) << note;
  ASSERT_EQ(annealed.joint_rotations.size(), first.joint_rotations.size());
  for (size_t j = 0; j < first.joint_rotations.size(); ++j)
    EXPECT_TRUE(annealed.joint_rotations[j].isApprox(first.joint_rotations[j], 1e-6f)) << j;
}

TEST_F(PipelineTest, WrongTargetCountNamesTheProblem) {
  ArticulateOptions options;
  auto targets = render_clip_targets(*renderer_, *asset_, "sit", 1.0f, options);
  targets.pop_back();
  test::expect_invalid_argument("7 target images given for 8 views",
                                [&] { articulate_to_targets(*renderer_, *asset_, targets, options); });
}

TEST_F(PipelineTest, UnknownClipListsTheClips) {
  test::expect_invalid_argument("sit", [&] { clip_pose(*asset_, "dance", 0.5f); });
}

TEST_F(PipelineTest, CancelledJobStopsWithCancelled) {
  ArticulateOptions options;
  const auto targets = render_clip_targets(*renderer_, *asset_, "sit", 1.0f, options);
  CancellationToken cancel;
  cancel.cancel();
  test::expect_error(ErrorCode::kCancelled, "",
                     [&] { articulate_to_targets(*renderer_, *asset_, targets, options, {}, cancel); });
}

}  // namespace
}  // namespace a3d::pipeline
