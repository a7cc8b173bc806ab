// The target-image mode end to end on the embedded sample: the targets are renders of the sample in
// a frame of its own "walk" clip, matched by the classical matcher (not by projected ground truth),
// so the recovered pose can be compared with the true one. (The "sit" frame is still out of reach
// of classical matches from the rest pose: 9.8 % → 4.7 % MPJPE; see benchmarks/REPORT.md.)
#include <gtest/gtest.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "job_progress.h"
#include "pipeline/articulate.h"
#include "support/expect_error.h"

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
  EXPECT_EQ(progress.stages, (std::vector<std::string>{"render", "keypoints", "solve", "save"}));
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
