// Pose-guided re-matching on a crafted scene: a smooth random texture moved by a known affine map,
// a view's matches that are partly right and partly a wrong-but-consistent cluster (a block of
// source pixels all sent 18 px off, as repeated atlas patches would be). The local verification
// cannot tell the cluster from the truth; a prediction close to the truth (as a multi-view solve
// would give) must reject it and grow the right matches.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/error.h"
#include "keypoints/local_consistency.h"
#include "keypoints/pose_guided.h"
#include "warped_texture.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

struct Scene : test::WarpedTexture {
  std::vector<Correspondence> matches;
  size_t first_wrong = 0;  // matches[first_wrong..] are the wrong cluster
  DensePrediction prediction;
};

const Eigen::Vector2f kClusterOffset(18.0f, 0.0f);
// The prediction's own error: the pose is never exact.
const Eigen::Vector2f kPredictionError(1.0f, -0.5f);

bool in_cluster(const Eigen::Vector2f& source_px) {
  return source_px.x() >= 150 && source_px.x() < 200 && source_px.y() >= 60 && source_px.y() < 110;
}

Scene make_scene() {
  Scene s{test::warped_texture(21, 6.0f, 1.03f, Eigen::Vector2f(3.0f, -2.0f)), {}, 0, {}};
  // Right matches on a sparse grid away from the cluster, then the cluster on a denser one.
  for (int y = 40; y <= 216; y += 16)
    for (int x = 40; x <= 216; x += 16) {
      Correspondence c;
      c.source_px = {x + 0.5f, y + 0.5f};
      if (in_cluster(c.source_px)) continue;
      c.target_px = apply(s.truth, c.source_px);
      c.confidence = 0.5f;
      s.matches.push_back(c);
    }
  s.first_wrong = s.matches.size();
  for (int y = 62; y < 110; y += 6)
    for (int x = 152; x < 200; x += 6) {
      Correspondence c;
      c.source_px = {x + 0.5f, y + 0.5f};
      c.target_px = apply(s.truth, c.source_px) + kClusterOffset;
      c.confidence = 0.5f;
      s.matches.push_back(c);
    }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  s.prediction.target_px = cv::Mat(test::kSceneSize, test::kSceneSize, CV_32FC2, cv::Scalar(nan, nan));
  s.prediction.visible = cv::Mat(test::kSceneSize, test::kSceneSize, CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < test::kSceneSize; ++y)
    for (int x = 0; x < test::kSceneSize; ++x) {
      if (s.source.triangle_ids.at<int32_t>(y, x) < 0) continue;
      const Eigen::Vector2f p = apply(s.truth, Eigen::Vector2f(x + 0.5f, y + 0.5f)) + kPredictionError;
      s.prediction.target_px.at<cv::Vec2f>(y, x) = cv::Vec2f(p.x(), p.y());
      s.prediction.visible.at<uint8_t>(y, x) = 255;
    }
  return s;
}

float truth_error(const Scene& s, const Correspondence& c) { return (apply(s.truth, c.source_px) - c.target_px).norm(); }

TEST(PoseGuided, TheClusterIsWrongButPassesTheLocalVerification) {
  // The premise of the scene: without a prediction the cluster cannot be told apart.
  const Scene s = make_scene();
  std::vector<MatchForVerification> m;
  for (const auto& c : s.matches) m.push_back({c.source_px, c.target_px, {c.source_px.x(), c.source_px.y(), 0.0f}});
  const auto keep = locally_consistent(m, test::kSceneSize);
  size_t wrong_kept = 0;
  for (size_t i = s.first_wrong; i < s.matches.size(); ++i) wrong_kept += keep[i];
  EXPECT_GT(wrong_kept, (s.matches.size() - s.first_wrong) * 9 / 10);
}

TEST(PoseGuided, RejectsTheWrongClusterAndGrowsTheRightMatches) {
  const Scene s = make_scene();
  PoseGuidedOptions o;
  o.radius_px = 4.0f;
  RematchCounts counts;
  const auto out = rematch_with_prediction(s.source, s.target, s.target_mask, {}, s.matches, s.prediction, nullptr, o,
                                           {}, {}, &counts);
  EXPECT_EQ(counts.rejected, static_cast<int>(s.matches.size() - s.first_wrong));
  EXPECT_EQ(counts.kept, static_cast<int>(s.first_wrong));
  EXPECT_GT(counts.added, 10 * static_cast<int>(s.matches.size()));
  ASSERT_GT(out.size(), 10 * s.matches.size());
  size_t in_cluster_region = 0;
  for (const Correspondence& c : out) {
    // Every match is where the texture really went, not where the prediction said (1 px off).
    EXPECT_LT(truth_error(s, c), 1.0f) << c.source_px.transpose() << " → " << c.target_px.transpose();
    in_cluster_region += in_cluster(c.source_px);
  }
  // The cluster's source region is matched again, rightly this time.
  EXPECT_GT(in_cluster_region, 50u);
}

TEST(PoseGuided, KeepsMatchesWhereTheOtherViewsDoNotTrustThePose) {
  // Evidence from other views: near the cluster (within the evidence reach of it) their matches
  // are far from the pose (the pose is wrong there), elsewhere they agree with it.
  const Scene s = make_scene();
  const float reach = PoseGuidedOptions{}.evidence_reach_px;
  const auto near_cluster = [&](const Eigen::Vector2f& p) {
    return p.x() >= 150 - reach && p.x() < 200 + reach && p.y() >= 60 - reach && p.y() < 110 + reach;
  };
  PoseGuidedOptions o;
  o.radius_px = 4.0f;
  std::vector<PoseEvidence> evidence;
  for (int y = 30; y < 230; y += 5)
    for (int x = 30; x < 230; x += 5)
      evidence.push_back({{x + 0.5f, y + 0.5f, 0.0f}, near_cluster(Eigen::Vector2f(x + 0.5f, y + 0.5f)) ? 20.0f : 0.5f});
  RematchCounts counts;
  rematch_with_prediction(s.source, s.target, s.target_mask, {}, s.matches, s.prediction, &evidence, o, {}, {},
                          &counts);
  // (Without geometry the evidence is placed in source pixels, and the reach is in pixels too.)
  EXPECT_EQ(counts.rejected, 0);
  EXPECT_EQ(counts.untrusted, static_cast<int>(s.matches.size() - s.first_wrong));
  // Where the other views agree with the pose it still guides: new matches are found there.
  EXPECT_GT(counts.added, 100);
}

TEST(PoseGuided, EachHalfCanBeSwitchedOff) {
  const Scene s = make_scene();
  PoseGuidedOptions o;
  o.radius_px = 4.0f;
  o.add = false;
  RematchCounts counts;
  const auto rejected_only =
      rematch_with_prediction(s.source, s.target, s.target_mask, {}, s.matches, s.prediction, nullptr, o, {}, {}, &counts);
  EXPECT_EQ(counts.added, 0);
  EXPECT_EQ(counts.rejected, static_cast<int>(s.matches.size() - s.first_wrong));
  EXPECT_LE(rejected_only.size(), s.first_wrong);
  for (const Correspondence& c : rejected_only) EXPECT_LT(truth_error(s, c), 1e-3f);
  o.add = true;
  o.reject = false;
  rematch_with_prediction(s.source, s.target, s.target_mask, {}, s.matches, s.prediction, nullptr, o, {}, {}, &counts);
  EXPECT_EQ(counts.rejected, 0);
  EXPECT_EQ(counts.kept, static_cast<int>(s.matches.size()));
  EXPECT_GT(counts.added, 0);
}

TEST(PoseGuided, BadInputIsRejectedWithTheProblemNamed) {
  const Scene s = make_scene();
  const auto expect_error = [&](const DensePrediction& p, const PoseGuidedOptions& o, const char* what) {
    a3d::test::expect_invalid_argument(
        what, [&] { rematch_with_prediction(s.source, s.target, s.target_mask, {}, s.matches, p, nullptr, o); });
  };
  DensePrediction small{cv::Mat(128, 128, CV_32FC2, cv::Scalar(0, 0)), cv::Mat(128, 128, CV_8UC1, cv::Scalar(0))};
  expect_error(small, {}, "CV_32FC2 of the render's size 256×256");
  DensePrediction no_mask{s.prediction.target_px, cv::Mat()};
  expect_error(no_mask, {}, "visibility mask");
  PoseGuidedOptions o;
  o.radius_px = 0.0f;
  expect_error(s.prediction, o, "radius 0 px");
}

}  // namespace
}  // namespace a3d::keypoints
