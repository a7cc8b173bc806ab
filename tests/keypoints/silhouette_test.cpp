// Silhouette pairs on crafted buffers: a square render beside a shifted square target. Every pair
// must pull its surface point toward the target's silhouette, and nothing is paired where the two
// agree.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "keypoints/silhouette.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

// A 64² view whose render covers [x0, x0 + 20)² with triangle id 7 and (b1, b2) = (x, y) / 64.
SourceView square_render(int x0) {
  SourceView v;
  v.triangle_ids = cv::Mat(64, 64, CV_32SC1, cv::Scalar(-1));
  v.barycentrics = cv::Mat(64, 64, CV_32FC2, cv::Scalar(0, 0));
  for (int y = x0; y < x0 + 20; ++y)
    for (int x = x0; x < x0 + 20; ++x) {
      v.triangle_ids.at<int32_t>(y, x) = 7;
      v.barycentrics.at<cv::Vec2f>(y, x) = cv::Vec2f(x / 64.0f, y / 64.0f);
    }
  v.mask = v.triangle_ids >= 0;
  return v;
}

cv::Mat square_mask(int x0) {
  cv::Mat m(64, 64, CV_8UC1, cv::Scalar(0));
  m(cv::Rect(x0, x0, 20, 20)).setTo(255);
  return m;
}

TEST(SilhouettePairs, PullTheRenderTowardTheTargetAndOnlyWhereTheyDisagree) {
  SilhouetteOptions o;
  o.stride_px = 1;
  const auto views = silhouette_correspondences({square_render(10)}, {square_mask(18)}, o);
  ASSERT_EQ(views.size(), 1u);
  ASSERT_FALSE(views[0].pairs.empty());
  for (const auto& c : views[0].pairs) {
    EXPECT_EQ(c.surface.triangle, 7u);
    EXPECT_FLOAT_EQ(c.confidence, o.confidence);
    // The anchor's own pixel (from its barycentrics) moves toward +x/+y, the target's direction.
    const Eigen::Vector2f from(c.surface.b1 * 64.0f + 0.5f, c.surface.b2 * 64.0f + 0.5f);
    const Eigen::Vector2f step = c.target_px - from;
    EXPECT_GE(step.x() + step.y(), 0.0f) << "from (" << from.x() << ", " << from.y() << ")";
    EXPECT_GE(step.norm(), o.min_distance_px - 1e-3f);
    // Every target lies in the target square.
    EXPECT_GE(c.target_px.x(), 18.0f);
    EXPECT_GE(c.target_px.y(), 18.0f);
  }
  // Identical silhouettes give no pair at all.
  EXPECT_TRUE(silhouette_correspondences({square_render(10)}, {square_mask(10)}, o)[0].pairs.empty());
}

TEST(SilhouettePairs, UncoveredTargetPixelsPullTheNearestSurfacePoint) {
  SilhouetteOptions o;
  o.stride_px = 1;
  // A target square much larger than the render: only the uncovered-target rule can fire.
  cv::Mat big(64, 64, CV_8UC1, cv::Scalar(0));
  big(cv::Rect(4, 4, 40, 40)).setTo(255);
  const auto views = silhouette_correspondences({square_render(10)}, {big}, o);
  ASSERT_FALSE(views[0].pairs.empty());
  for (const auto& c : views[0].pairs) {
    const Eigen::Vector2f from(c.surface.b1 * 64.0f + 0.5f, c.surface.b2 * 64.0f + 0.5f);
    EXPECT_GE(from.x(), 10.0f);  // an anchor of the render's square
    EXPECT_LT(from.x(), 30.0f);
    EXPECT_GT(big.at<uint8_t>(static_cast<int>(c.target_px.y()), static_cast<int>(c.target_px.x())), 0);
    EXPECT_GE((c.target_px - from).norm(), o.min_distance_px - 1e-3f);
    EXPECT_LE((c.target_px - from).norm(), o.max_distance_px + 1.0f);
  }
}

TEST(SilhouettePairs, BadInputNamesTheProblem) {
  test::expect_invalid_argument("2 target masks", [] {
    silhouette_correspondences({square_render(10)}, {square_mask(10), square_mask(10)});
  });
  test::expect_invalid_argument("view 0", [] {
    silhouette_correspondences({square_render(10)}, {cv::Mat(32, 32, CV_8UC1, cv::Scalar(0))});
  });
  SilhouetteOptions o;
  o.confidence = 0;
  test::expect_invalid_argument("confidence", [&] {
    silhouette_correspondences({square_render(10)}, {square_mask(10)}, o);
  });
}

}  // namespace
}  // namespace a3d::keypoints
