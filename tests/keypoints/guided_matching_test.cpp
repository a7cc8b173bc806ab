// Guided matching on crafted images: a smooth random texture moved by a known affine map, a few
// exact seed matches; every densified match must land where the map sends its source pixel.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "keypoints/guided_matching.h"
#include "warped_texture.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

using test::smooth_texture;

struct Scene : test::WarpedTexture {
  std::vector<Correspondence> seeds;
};

Eigen::Vector2f moved(const Scene& s, const Eigen::Vector2f& p) { return apply(s.truth, p); }

// The texture rotated by 8°, scaled by 1.05 and shifted by (4, −3) px, with a few exact seeds.
Scene make_scene() {
  Scene s{test::warped_texture(11, 8.0f, 1.05f, Eigen::Vector2f(4.0f, -3.0f)), {}};
  for (int y = 60; y <= 196; y += 34)
    for (int x = 60; x <= 196; x += 34) {
      Correspondence c;
      c.source_px = {x + 0.5f, y + 0.5f};
      c.target_px = moved(s, c.source_px);
      s.seeds.push_back(c);
    }
  return s;
}

TEST(GuidedMatching, DensifiesSeedsIntoManyMatchesWhereTheLocalMapSendsThem) {
  const Scene s = make_scene();
  const auto added = guided_matches(s.source, s.target, s.target_mask, {}, s.seeds);
  ASSERT_GT(added.size(), 10 * s.seeds.size());
  int within_half_px = 0;
  for (const Correspondence& c : added) {
    const float error = (moved(s, c.source_px) - c.target_px).norm();
    EXPECT_LT(error, 1.0f) << c.source_px.transpose();
    within_half_px += error < 0.5f;
    EXPECT_GE(c.confidence, GuidedMatchingOptions{}.min_ncc);
    EXPECT_LE(c.confidence, 1.0f);
  }
  // Sub-pixel peaks: most land within half a pixel.
  EXPECT_GT(within_half_px, static_cast<int>(0.9 * added.size()));
  // Seeds' own pixels are not matched again.
  for (const Correspondence& c : added)
    for (const Correspondence& seed : s.seeds) EXPECT_GT((c.source_px - seed.source_px).norm(), 0.9f);
}

TEST(GuidedMatching, IsDeterministic) {
  const Scene s = make_scene();
  const auto a = guided_matches(s.source, s.target, s.target_mask, {}, s.seeds);
  const auto b = guided_matches(s.source, s.target, s.target_mask, {}, s.seeds);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].target_px, b[i].target_px);
}

TEST(GuidedMatching, ATargetWithoutTheTextureGivesNoMatches) {
  // The same seeds over an unrelated texture: the correlation never reaches the threshold, so
  // the seeds' map alone does not invent matches.
  const Scene s = make_scene();
  const auto added = guided_matches(s.source, smooth_texture(12), s.target_mask, {}, s.seeds);
  EXPECT_LT(added.size(), 5u) << added.size();
}

TEST(GuidedMatching, TooFewSeedsOrRoundsOffGiveNothing) {
  const Scene s = make_scene();
  const std::vector<Correspondence> three(s.seeds.begin(), s.seeds.begin() + 3);
  EXPECT_TRUE(guided_matches(s.source, s.target, s.target_mask, {}, three).empty());
  GuidedMatchingOptions off;
  off.rounds = 0;
  EXPECT_TRUE(guided_matches(s.source, s.target, s.target_mask, {}, s.seeds, off).empty());
}

TEST(GuidedMatching, BadInputIsRejectedWithTheProblemNamed) {
  const Scene s = make_scene();
  const auto expect_error = [&](const cv::Mat& image, const cv::Mat& mask, const GuidedMatchingOptions& o,
                                const char* what) {
    a3d::test::expect_invalid_argument(what, [&] { guided_matches(s.source, image, mask, {}, s.seeds, o); });
  };
  cv::Mat small;
  cv::resize(s.target, small, cv::Size(128, 128));
  expect_error(small, s.target_mask, {}, "target image 128x128");
  GuidedMatchingOptions o;
  o.min_ncc = 1.5f;
  expect_error(s.target, s.target_mask, o, "min NCC");
  o = {};
  o.patch_radius_px = 0;
  expect_error(s.target, s.target_mask, o, "patch radius");
  o = {};
  o.rounds = -1;
  expect_error(s.target, s.target_mask, o, "rounds");
}

}  // namespace
}  // namespace a3d::keypoints
