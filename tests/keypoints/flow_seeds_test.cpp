// Flow seeds on crafted images: a smooth random texture moved by a known small affine map; every
// seed must land where the map sends its source pixel, and occluded or flat parts give none.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "keypoints/flow_seeds.h"
#include "keypoints/local_consistency.h"
#include "warped_texture.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

using test::kSceneSize;
using test::smooth_texture;
using Scene = test::WarpedTexture;
constexpr int kSize = kSceneSize;

// The texture rotated by 4° and shifted by (6, −4) px.
Scene make_scene() { return test::warped_texture(5, 4.0f, 1.0f, Eigen::Vector2f(6.0f, -4.0f)); }

TEST(FlowSeeds, LandWhereTheTrueMotionSendsTheirSourcePixels) {
  const Scene s = make_scene();
  const auto seeds = flow_seeds(s.source, s.target, s.target_mask, {});
  // A 4-px grid over the 197² interior (patches clear of the border) is ~2400 pixels.
  ASSERT_GT(seeds.size(), 1500u);
  int within_half_px = 0;
  for (const Correspondence& c : seeds) {
    const float error = (apply(s.truth, c.source_px) - c.target_px).norm();
    EXPECT_LT(error, 1.5f) << c.source_px.transpose();
    within_half_px += error < 0.5f;
    EXPECT_GE(c.confidence, 0.0f);
    EXPECT_LE(c.confidence, 1.0f);
    // The whole patch is on the surface: no seed within the patch radius of the silhouette.
    EXPECT_GE(c.source_px.x(), 24 + 5);
    EXPECT_LE(c.source_px.x(), kSize - 24 - 5);
  }
  EXPECT_GT(within_half_px, static_cast<int>(0.9 * seeds.size()));
}

TEST(FlowSeeds, TheRoundTripRemovesMostSeedsOfAPartHiddenInTheTarget) {
  Scene s = make_scene();
  // The target's right part covered by an unrelated texture (an occluder): the flow there has no
  // true answer. The round trip rejects most of it (measured: 1080 → 228 of the seeds whose
  // true position is hidden, while 1331 of 1420 visible ones stay); the smooth flow field also
  // comes back consistently over part of the occluder, which is why the matcher verifies the
  // seeds with the local-affine rule afterwards.
  const cv::Rect hidden(140, 0, kSize - 140, kSize);
  smooth_texture(99)(hidden).copyTo(s.target(hidden));
  const auto count = [&](const FlowSeedOptions& o) {
    std::pair<int, int> hidden_visible{0, 0};
    for (const Correspondence& c : flow_seeds(s.source, s.target, s.target_mask, {}, o)) {
      const float x = apply(s.truth, c.source_px).x();
      if (x > hidden.x + 8) ++hidden_visible.first;
      if (x < hidden.x - 8) {
        ++hidden_visible.second;
        EXPECT_LT((apply(s.truth, c.source_px) - c.target_px).norm(), 3.0f) << c.source_px.transpose();
      }
    }
    return hidden_visible;
  };
  FlowSeedOptions no_round_trip;
  no_round_trip.max_round_trip_px = 1e4f;
  const auto [hidden_before, visible_before] = count(no_round_trip);
  const auto [hidden_after, visible_after] = count({});
  ASSERT_GT(hidden_before, 500);
  EXPECT_LT(hidden_after, hidden_before / 3) << hidden_after << " of " << hidden_before;
  EXPECT_GT(visible_after, 0.85 * visible_before) << visible_after << " of " << visible_before;
}

TEST(FlowSeeds, TextureFloorsDropFlatPatches) {
  Scene s = make_scene();
  s.source.colour(cv::Rect(24, 24, 100, kSize - 48)).setTo(cv::Scalar(128, 128, 128));
  FlowSeedOptions floors;
  floors.min_patch_contrast = 6.0f;
  floors.min_corner_gradient = 1.0f;
  const auto seeds = flow_seeds(s.source, s.target, s.target_mask, {}, floors);
  ASSERT_GT(seeds.size(), 500u);  // the textured part still has its seeds
  for (const Correspondence& c : seeds)
    EXPECT_GT(c.source_px.x(), 124.0f - 5.0f) << "a seed on the flat part at " << c.source_px.transpose();
}

TEST(FlowSeeds, BadInputIsRejectedWithTheProblemNamed) {
  const Scene s = make_scene();
  const auto expect_error = [&](const cv::Mat& target, const cv::Mat& mask, const FlowSeedOptions& o, const char* what) {
    a3d::test::expect_invalid_argument(what, [&] { flow_seeds(s.source, target, mask, {}, o); });
  };
  cv::Mat small;
  cv::resize(s.target, small, cv::Size(128, 128));
  expect_error(small, s.target_mask, {}, "target image 128x128");
  FlowSeedOptions o;
  o.grid_step_px = 0;
  expect_error(s.target, s.target_mask, o, "grid step 0");
  o = {};
  o.max_round_trip_px = -1;
  expect_error(s.target, s.target_mask, o, "round-trip tolerance -1");
  o = {};
  o.upscale = 8;
  expect_error(s.target, s.target_mask, o, "upscale 8");
}

}  // namespace
}  // namespace a3d::keypoints
