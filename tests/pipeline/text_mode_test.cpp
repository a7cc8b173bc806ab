// The text mode end to end on the goldens' tiny model (random weights: the generated views are
// noise, so these tests check the job's mechanics — stages, events, the shared inversion, the
// output asset, cancellation and errors — never the quality of the pose). Noise targets give the
// classical matcher nothing to match, so the jobs that must reach the solve use the diffusion
// features of the same resident tiny UNet (the features method), which always pair some points.
#include <gtest/gtest.h>

#include <algorithm>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "diffusion/model.h"
#include "job_progress.h"
#include "pipeline/evaluation.h"
#include "pipeline/text_mode.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::pipeline {
namespace {

class TextModeTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    model_ = new diffusion::MvDreamModel(diffusion::MvDreamModel::load(test::shared_path("goldens/tiny")));
    asset_ = new asset::Asset(asset::make_sample_asset());
    renderer_ = render::Renderer::create().release();
    keypoint_models_ = new keypoints::KeypointModels;
    keypoint_models_->features = resident_feature_extractor(*model_);
  }
  static void TearDownTestSuite() {
    delete keypoint_models_;
    delete renderer_;
    delete asset_;
    delete model_;
  }

  // Small and fast: 4 views of 128 px (the tiny model's size), 3 + 3 DDIM steps.
  static ArticulateOptions options() {
    ArticulateOptions o;
    o.views = 4;
    o.image_size = 128;
    o.keypoints.method = keypoints::Method::kFeatures;
    o.solve.max_iterations = 20;
    return o;
  }
  static TextModeOptions text_options() {
    TextModeOptions t;
    t.rsactrl.steps = 3;
    t.rsactrl.depth = 2;
    return t;
  }

  static diffusion::MvDreamModel* model_;
  static asset::Asset* asset_;
  static render::Renderer* renderer_;
  static keypoints::KeypointModels* keypoint_models_;
};
diffusion::MvDreamModel* TextModeTest::model_ = nullptr;
asset::Asset* TextModeTest::asset_ = nullptr;
render::Renderer* TextModeTest::renderer_ = nullptr;
keypoints::KeypointModels* TextModeTest::keypoint_models_ = nullptr;

bool has_stage(const ArticulateResult& r, const std::string& stage) {
  return std::any_of(r.timings.begin(), r.timings.end(), [&](const StageTiming& t) { return t.stage == stage; });
}

TEST_F(TextModeTest, SecondPromptReusesTheInversion) {
  ArticulationCache cache;
  test::JobProgress first_events, second_events;
  const TextArticulateResult first = articulate_prompt(*renderer_, *model_, *asset_, "a quadruped sitting",
                                                       options(), text_options(), &cache, *keypoint_models_, {},
                                                       first_events.callback());
  EXPECT_EQ(first_events.stages, (std::vector<std::string>{"render", "encode", "inversion", "articulation", "decode",
                                                           "keypoints", "solve", "refine", "save"}));
  EXPECT_TRUE(first_events.monotonic);
  EXPECT_DOUBLE_EQ(first_events.last_fraction, 1.0);
  EXPECT_FALSE(first.text.cache_hit);
  EXPECT_TRUE(first.text.inversion_ran);
  EXPECT_TRUE(has_stage(first.job, "inversion"));
  EXPECT_EQ(first.text.source_prompt, "a quadruped");
  EXPECT_EQ(first.text.depth, 2);
  EXPECT_EQ(first.text.cache.misses, 1);
  EXPECT_EQ(first.text.cache.hits, 0);
  EXPECT_EQ(first.text.cache.entries, 1u);
  EXPECT_GT(first.text.cache.bytes, 0u);

  const TextArticulateResult second = articulate_prompt(*renderer_, *model_, *asset_, "a quadruped jumping",
                                                        options(), text_options(), &cache, *keypoint_models_, {},
                                                        second_events.callback());
  EXPECT_TRUE(second.text.cache_hit);
  EXPECT_FALSE(second.text.inversion_ran);
  EXPECT_FALSE(has_stage(second.job, "inversion"));
  EXPECT_FALSE(has_stage(second.job, "render"));
  EXPECT_TRUE(has_stage(second.job, "articulation"));
  EXPECT_EQ(second.text.cache.hits, 1);
  EXPECT_EQ(second.text.cache.misses, 1);
  // No UNet work for the source side: only the articulation's 3 steps on 2V frames with CFG.
  EXPECT_EQ(second.text.unet_calls, 3);
  EXPECT_LT(second.text.unet_calls, first.text.unet_calls);
  EXPECT_EQ(second_events.stages.front(), "inversion");  // one event: reused
  EXPECT_TRUE(second_events.monotonic);
  EXPECT_DOUBLE_EQ(second_events.last_fraction, 1.0);
  // Different prompts, different generated targets.
  ASSERT_EQ(second.job.targets.size(), 4u);
  EXPECT_GT(cv::norm(first.job.targets[0], second.job.targets[0], cv::NORM_L1), 0.0);

  // The output is the same rigged asset, posed as solved.
  const asset::Asset reloaded = asset::load_asset_bytes(second.job.glb, "posed.glb");
  ASSERT_EQ(reloaded.skeleton.joints.size(), asset_->skeleton.joints.size());
  ASSERT_EQ(reloaded.mesh.vertex_count(), asset_->mesh.vertex_count());
  EXPECT_NE(asset::find_clip(reloaded, "articulate3d"), nullptr);
  const auto posed = asset::posed_vertices(reloaded, asset::rest_pose(reloaded.tree));
  const auto expected = asset::posed_vertices(*asset_, second.job.pose);
  const float diagonal = asset::bounds(expected).diagonal();
  for (size_t i = 0; i < posed.size(); i += 17) ASSERT_LT((posed[i] - expected[i]).norm(), 1e-4f * diagonal);
  EXPECT_EQ(second.job.joint_rotations.size(), asset_->skeleton.joints.size());
  EXPECT_GT(second.job.correspondences.total_pairs(), 0u);
  EXPECT_GT(pose_error(*asset_, second.job.pose, asset::rest_pose(asset_->tree)).vertex_percent, 0.0);
  EXPECT_EQ(second.job.contact_sheet.rows, 4 * 128);
}

// Forwards to a real extractor and counts the calls.
class CountingExtractor : public keypoints::FeatureExtractor {
 public:
  explicit CountingExtractor(std::shared_ptr<const keypoints::FeatureExtractor> inner) : inner_(std::move(inner)) {}
  std::vector<keypoints::FeatureMap> extract(const std::vector<cv::Mat>& images,
                                             const std::vector<render::Camera>& cameras) const override {
    ++calls;
    return inner_->extract(images, cameras);
  }
  std::string describe() const override { return inner_->describe(); }
  mutable int calls = 0;

 private:
  std::shared_ptr<const keypoints::FeatureExtractor> inner_;
};

TEST_F(TextModeTest, SourceKeypointsAreComputedOncePerAsset) {
  const auto counting = std::make_shared<CountingExtractor>(keypoint_models_->features);
  keypoints::KeypointModels models;
  models.features = counting;
  ArticulationCache cache;
  const MultiPromptResult result =
      articulate_prompts(*renderer_, *model_, *asset_, {"a quadruped sitting", "a quadruped lying down"}, options(),
                         text_options(), &cache, models);
  // The rest renders once; then per prompt its targets once, and one call per refinement round
  // (that round's renders of the current pose against the targets).
  const auto rounds_run = [](const ArticulateResult& job) { return static_cast<int>(job.rounds.size()) - 1; };
  ASSERT_GE(rounds_run(result.prompts[0].job), 1);
  EXPECT_EQ(counting->calls, 1 + (1 + rounds_run(result.prompts[0].job)) + (1 + rounds_run(result.prompts[1].job)));
  EXPECT_TRUE(has_stage(result.prompts[0].job, "source keypoints"));
  EXPECT_FALSE(has_stage(result.prompts[1].job, "source keypoints"));
  EXPECT_GT(result.prompts[1].job.correspondences.total_pairs(), 0u);
  // A later job on the same asset reuses the rest renders' keypoints from the cache too.
  const int before = counting->calls;
  const TextArticulateResult later = articulate_prompt(*renderer_, *model_, *asset_, "a quadruped jumping", options(),
                                                       text_options(), &cache, models);
  EXPECT_FALSE(has_stage(later.job, "source keypoints"));
  EXPECT_EQ(counting->calls, before + 1 + rounds_run(later.job));
}

TEST_F(TextModeTest, SeveralPromptsShareOneInversionAndOneClip) {
  test::JobProgress events;
  const MultiPromptResult result =
      articulate_prompts(*renderer_, *model_, *asset_, {"a quadruped sitting", "a quadruped lying down"}, options(),
                         text_options(), nullptr, *keypoint_models_, {}, events.callback());
  ASSERT_EQ(result.prompts.size(), 2u);
  EXPECT_TRUE(result.prompts[0].text.inversion_ran);
  EXPECT_FALSE(result.prompts[1].text.inversion_ran);
  EXPECT_TRUE(result.prompts[1].text.cache_hit);
  EXPECT_EQ(std::count(events.stages.begin(), events.stages.end(), "inversion"), 1);
  EXPECT_EQ(std::count(events.stages.begin(), events.stages.end(), "articulation"), 2);
  EXPECT_TRUE(events.monotonic);
  EXPECT_DOUBLE_EQ(events.last_fraction, 1.0);

  const asset::Asset reloaded = asset::load_asset_bytes(result.glb, "posed.glb");
  ASSERT_EQ(reloaded.skeleton.joints.size(), asset_->skeleton.joints.size());
  const asset::AnimationClip* clip = asset::find_clip(reloaded, "articulate3d");
  ASSERT_NE(clip, nullptr);
  // rest, prompt 0, prompt 1: three keys on every animated channel.
  ASSERT_FALSE(clip->channels.empty());
  for (const auto& channel : clip->channels) EXPECT_EQ(channel.times.size(), 3u);
  const auto at_1 = asset::posed_vertices(reloaded, asset::sample_clip(reloaded, *clip, 0.5f));
  const auto expected = asset::posed_vertices(*asset_, result.prompts[0].job.pose);
  const float diagonal = asset::bounds(expected).diagonal();
  for (size_t i = 0; i < at_1.size(); i += 23) ASSERT_LT((at_1[i] - expected[i]).norm(), 1e-3f * diagonal);
}

TEST_F(TextModeTest, CancellationMidArticulationStopsWithinAStep) {
  ArticulationCache cache;
  CancellationToken cancel;
  int articulation_events_after_cancel = 0;
  bool cancelled = false;
  const ProgressFn progress = [&](const ProgressEvent& e) {
    if (e.stage != "articulation" || e.step == 0) return;
    if (cancelled) ++articulation_events_after_cancel;
    if (e.step == 1) {
      cancel.cancel();
      cancelled = true;
    }
  };
  test::expect_error(ErrorCode::kCancelled, "articulation", [&] {
    articulate_prompt(*renderer_, *model_, *asset_, "a quadruped sitting", options(), text_options(), &cache,
                      *keypoint_models_, cancel, progress);
  });
  EXPECT_TRUE(cancelled);
  EXPECT_EQ(articulation_events_after_cancel, 0);
  // The source side finished before the cancel and stays cached for the next job.
  EXPECT_EQ(cache.stats().entries, 1u);
}

TEST_F(TextModeTest, BadInputNamesTheProblem) {
  auto expect_error = [&](const std::string& prompt, const ArticulateOptions& o, const TextModeOptions& t,
                          ErrorCode code, const std::string& words) {
    test::expect_error(code, words, [&] { articulate_prompt(*renderer_, *model_, *asset_, prompt, o, t, nullptr); });
  };
  expect_error("  ", options(), text_options(), ErrorCode::kInvalidArgument, "target prompt is empty");
  ArticulateOptions wrong_size = options();
  wrong_size.image_size = 256;
  expect_error("a quadruped sitting", wrong_size, text_options(), ErrorCode::kInvalidArgument,
               "does not match the model's 128");
  TextModeOptions deep = text_options();
  deep.rsactrl.depth = 9;
  expect_error("a quadruped sitting", options(), deep, ErrorCode::kInvalidArgument, "depth 9 outside");
  // A method whose model is not loaded fails in the keypoint stage, and says so.
  ArticulateOptions superanimal = options();
  superanimal.keypoints.method = keypoints::Method::kSuperAnimal;
  expect_error("a quadruped sitting", superanimal, text_options(), ErrorCode::kFailedPrecondition, "keypoints: ");
}

TEST_F(TextModeTest, NoCorrespondencesFailsInTheKeypointStageWithPartialArtefacts) {
  ArticulateOptions classical = options();
  classical.keypoints.method = keypoints::Method::kClassical;
  // A detector threshold no response reaches and no flow seeds: no correspondence can exist, whatever
  // the tiny model's noise targets look like (by chance they hold a few matches for the default
  // matcher, and which ones changes with the attention's rounding).
  classical.keypoints.classical.akaze_threshold = 1e6f;
  classical.keypoints.classical.flow_seeds = false;
  try {
    articulate_prompt(*renderer_, *model_, *asset_, "a quadruped sitting", classical, text_options(), nullptr);
    FAIL() << "no error";
  } catch (const JobFailure& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition) << e.what();
    EXPECT_NE(std::string(e.what()).find("keypoints: no correspondences"), std::string::npos) << e.what();
    // What the job had made is kept: the renders it posed from and the targets it generated.
    EXPECT_EQ(e.partial().source_renders.size(), 4u);
    ASSERT_EQ(e.partial().targets.size(), 4u);
    EXPECT_EQ(e.partial().targets[0].cols, 128);
    EXPECT_TRUE(e.partial().glb.empty());
  }
}

TEST_F(TextModeTest, CacheIsBoundedAndKeyedBySourcePrompt) {
  ArticulationCache cache({1, ~size_t{0}});
  TextModeOptions fox = text_options();
  fox.source_prompt = "a fox";
  const auto a = articulate_prompt(*renderer_, *model_, *asset_, "a fox sitting", options(), fox, &cache, *keypoint_models_);
  TextModeOptions dog = text_options();
  dog.source_prompt = "a dog";
  const auto b = articulate_prompt(*renderer_, *model_, *asset_, "a dog sitting", options(), dog, &cache, *keypoint_models_);
  EXPECT_TRUE(a.text.inversion_ran);
  EXPECT_TRUE(b.text.inversion_ran);  // another source prompt: another inversion
  EXPECT_EQ(b.text.source_prompt, "a dog");
  const ArticulationCacheStats stats = cache.stats();
  EXPECT_EQ(stats.misses, 2);
  EXPECT_EQ(stats.evictions, 1);
  EXPECT_EQ(stats.entries, 1u);
}

TEST(DefaultSourcePrompt, FromTheAssetName) {
  asset::Asset a;
  a.name = "Fox";
  EXPECT_EQ(default_source_prompt(a), "a fox");
  a.name = "ShibaInu.glb";
  EXPECT_EQ(default_source_prompt(a), "a shiba inu");
  a.name = "alpaca_rigged_v2";
  EXPECT_EQ(default_source_prompt(a), "an alpaca");
  a.name = "model_01";
  EXPECT_EQ(default_source_prompt(a), "an animal");
}

}  // namespace
}  // namespace a3d::pipeline
