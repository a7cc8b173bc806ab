// The classical matcher and the lifting on real render → animation-frame pairs.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include <opencv2/imgproc.hpp>

#include "asset/gltf_io.h"
#include "asset/sample.h"
#include "core/error.h"
#include "keypoints/classical.h"
#include "keypoints/find_correspondences.h"
#include "keypoints/lifting.h"
#include "render_pairs.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

class ClassicalOnRenders : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { renderer_ = render::Renderer::create(); }
  static void TearDownTestSuite() { renderer_.reset(); }

  static test::RenderPair pair(asset::Asset asset, const std::string& clip, float time) {
    return test::make_render_pair(*renderer_, std::move(asset), clip, time);
  }

  static inline std::unique_ptr<render::Renderer> renderer_;
};

TEST_F(ClassicalOnRenders, SampleAssetWalkFrameGivesManyAccurateMatchesPerView) {
  const auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  const auto views = match_classical(p.sources, p.targets, p.geometry);
  test::expect_views_on_target(p, views);
}

TEST_F(ClassicalOnRenders, SampleAssetSitFrameGivesManyAccurateMatchesPerView) {
  // The larger pose change (legs folded under the body) that unverified matching left below target.
  const auto p = pair(asset::make_sample_asset(), "sit", 0.5f);
  const auto views = match_classical(p.sources, p.targets, p.geometry);
  test::expect_views_on_target(p, views);
}

// Real textured assets: guided matching after the local verification brings every view to the
// target (benchmarks/keypoints/REPORT.md lists the pairs where some views still miss it).
TEST_F(ClassicalOnRenders, KhronosFoxWalkFrameGivesManyAccurateMatchesPerView) {
  const auto p = pair(asset::load_asset_file(test::shared_path("assets/khronos/Fox.glb")), "Walk", 0.3f);
  const auto views = match_classical(p.sources, p.targets, p.geometry);
  test::expect_views_on_target(p, views);
}

TEST_F(ClassicalOnRenders, CesiumManFramesGiveManyAccurateMatchesPerView) {
  for (const float time : {0.6f, 1.2f, 1.8f}) {
    SCOPED_TRACE(time);
    const auto p = pair(asset::load_asset_file(test::shared_path("assets/khronos/CesiumMan.glb")), "", time);
    const auto views = match_classical(p.sources, p.targets, p.geometry);
    test::expect_views_on_target(p, views);
  }
}

// The Fox's end-on view (5) of this frame keeps only 16 verified detector matches; the flow seeds
// give it its basis (benchmarks/keypoints/REPORT.md).
TEST_F(ClassicalOnRenders, KhronosFoxSurveyFrameGivesManyAccurateMatchesPerView) {
  const auto p = pair(asset::load_asset_file(test::shared_path("assets/khronos/Fox.glb")), "Survey", 1.5f);
  const auto views = match_classical(p.sources, p.targets, p.geometry);
  test::expect_views_on_target(p, views);
  // Only the sparse views are seeded: every other view is exactly what the matcher gives without seeds.
  ClassicalOptions unseeded;
  unseeded.flow_seeds = false;
  const auto without = match_classical(p.sources, p.targets, p.geometry, unseeded);
  ClassicalOptions verified_only = unseeded;
  verified_only.guided.rounds = 0;
  const auto detector = match_classical(p.sources, p.targets, p.geometry, verified_only);
  int seeded = 0;
  for (size_t v = 0; v < views.size(); ++v) {
    if (static_cast<int>(detector[v].pairs.size()) < ClassicalOptions{}.flow_below_verified) {
      ++seeded;
      EXPECT_GT(views[v].pairs.size(), 2 * without[v].pairs.size()) << "view " << v;
      continue;
    }
    ASSERT_EQ(views[v].pairs.size(), without[v].pairs.size()) << "view " << v;
    for (size_t i = 0; i < views[v].pairs.size(); ++i)
      EXPECT_EQ(views[v].pairs[i].target_px, without[v].pairs[i].target_px) << "view " << v << " match " << i;
  }
  EXPECT_GE(seeded, 1);
}

// The phoenix maps its left and right wings (and its tail feathers) onto one texture region, so
// in the views from the front and back quarters the matcher finds the right texel on the wrong
// wing for most matches. Re-anchoring each on the texture twin that explains it with the least
// motion (texture_twins.h) brings those views to the target. The end-on views 3 and 7, where the
// wings are seen edge-on, stay sparse (benchmarks/keypoints/REPORT.md).
TEST_F(ClassicalOnRenders, PhoenixMatchesOnSharedTextureAreAnchoredOnTheRightWing) {
  const auto p = pair(asset::load_asset_file(test::shared_path("assets/sketchfab/phoenix_bird.glb")), "", 1.0f);
  const auto views = match_classical(p.sources, p.targets, p.geometry);
  ClassicalOptions unresolved;
  unresolved.twins.enabled = false;
  const auto without = match_classical(p.sources, p.targets, p.geometry, unresolved);
  test::expect_views_on_target(p, views, {0, 1, 2, 4, 5, 6});
  ASSERT_EQ(without.size(), 8u);
  for (const int v : {0, 2, 4, 6}) {
    EXPECT_EQ(views[v].pairs.size(), without[v].pairs.size()) << "view " << v << ": resolution only re-anchors";
    EXPECT_LT(test::count_inliers(p, {without[v]}).ratio(), 0.5) << "view " << v << " without resolution";
  }
}

TEST_F(ClassicalOnRenders, GuidedMatchingMultipliesTheVerifiedMatchesAtAHighInlierRatio) {
  const auto p = pair(asset::load_asset_file(test::shared_path("assets/khronos/CesiumMan.glb")), "", 0.6f);
  ClassicalOptions verified_only;
  verified_only.guided.rounds = 0;
  verified_only.flow_seeds = false;
  const auto before = test::count_inliers(p, match_classical(p.sources, p.targets, p.geometry, verified_only));
  const auto after = test::count_inliers(p, match_classical(p.sources, p.targets, p.geometry));
  EXPECT_GT(after.matches, 2 * before.matches);
  EXPECT_GE(after.ratio(), 0.9);
  EXPECT_GT(before.ratio(), 0.9);
}

TEST_F(ClassicalOnRenders, LocalVerificationRaisesTheInlierRatioOnTheKhronosFox) {
  // A real textured asset; without verification about one match in ten is wrong on this frame.
  const auto p = pair(asset::load_asset_file(test::shared_path("assets/khronos/Fox.glb")), "Walk", 0.3f);
  ClassicalOptions unverified;
  unverified.verify_locally = false;
  const auto fraction = [&](const std::vector<ViewCorrespondences>& views) { return test::count_inliers(p, views).ratio(); };
  const auto before = match_classical(p.sources, p.targets, p.geometry, unverified);
  const auto after = match_classical(p.sources, p.targets, p.geometry);
  EXPECT_GE(fraction(after), 0.85);
  EXPECT_GT(fraction(after), fraction(before) + 0.02);
  size_t total = 0;
  for (const auto& v : after) total += v.pairs.size();
  EXPECT_GE(total, 8u * 50u);
}

TEST_F(ClassicalOnRenders, EveryLiftedPointIsOnTheMeshAndProjectsOntoItsKeypoint) {
  const auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  const size_t triangles = p.asset.mesh.triangle_count();
  // The SIFT configuration this test was written for. With the AKAZE defaults only 88 % of view
  // 5's raw matches lift (more detections near the silhouette); the verified output is lifted by
  // construction and is checked by the tests above.
  ClassicalOptions sift;
  sift.detector = ClassicalOptions::Detector::kSift;
  sift.ratio = 0.8f;
  for (size_t v = 0; v < p.sources.size(); ++v) {
    const auto matches =
        match_images(p.sources[v].colour, p.sources[v].mask, p.targets[v].image, p.targets[v].mask, sift);
    ASSERT_FALSE(matches.empty());
    int lifted_count = 0;
    for (const ImageMatch& m : matches) {
      const auto lifted = lift_to_surface(p.sources[v], p.geometry, m.source_px);
      if (!lifted) continue;
      ++lifted_count;
      const asset::SurfacePoint& s = lifted->surface;
      ASSERT_LT(s.triangle, triangles);
      EXPECT_GE(s.b1, -1e-4f);
      EXPECT_GE(s.b2, -1e-4f);
      EXPECT_LE(s.b1 + s.b2, 1.0f + 1e-4f);
      const Eigen::Vector2f projected = p.cameras[v].project(surface_position(p.geometry, s));
      EXPECT_LT((projected - lifted->source_px).norm(), 1e-2f);
      EXPECT_LT((projected - m.source_px).norm(), 1.0f + lifted->snap_distance_px) << "view " << v;
      if (lifted->snap_distance_px == 0) EXPECT_LT((projected - m.source_px).norm(), 1.0f);
    }
    EXPECT_GT(lifted_count, 0.9 * matches.size()) << "view " << v;
  }
}

TEST_F(ClassicalOnRenders, LiftingWithoutGeometryStaysWithinThePixel) {
  const auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  const SourceGeometry none;
  int checked = 0;
  for (int y = 3; y < 256; y += 7) {
    for (int x = 5; x < 256; x += 7) {
      const Eigen::Vector2f q(x + 0.31f, y + 0.77f);
      const auto lifted = lift_to_surface(p.sources[0], none, q);
      if (!lifted || lifted->snap_distance_px > 0) continue;
      ++checked;
      const Eigen::Vector2f projected = p.cameras[0].project(surface_position(p.geometry, lifted->surface));
      EXPECT_LT((projected - q).norm(), 1.0f);
    }
  }
  EXPECT_GT(checked, 100);
}

TEST_F(ClassicalOnRenders, OffSilhouetteKeypointsSnapToTheNearestForegroundPixelOrAreDropped) {
  const auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  const SourceView& view = p.sources[0];
  int snapped = 0, dropped = 0;
  for (int y = 1; y + 1 < view.mask.rows; ++y) {
    for (int x = 1; x + 1 < view.mask.cols; ++x) {
      if (view.triangle_ids.at<int32_t>(y, x) >= 0) continue;
      const Eigen::Vector2f q(x + 0.5f, y + 0.5f);
      const auto lifted = lift_to_surface(view, p.geometry, q);
      const auto nearest = nearest_foreground_pixel(view.triangle_ids, q, 3.0f);
      if (!nearest) {
        EXPECT_FALSE(lifted) << x << "," << y;
        ++dropped;
        continue;
      }
      if (!lifted) continue;  // a degenerate anchor may still be rejected
      ++snapped;
      EXPECT_GT(lifted->snap_distance_px, 0.0f);
      EXPECT_LE(lifted->snap_distance_px, 3.0f);
      EXPECT_GE(view.triangle_ids.at<int32_t>(nearest->y(), nearest->x()), 0);
      const Eigen::Vector2f projected = p.cameras[0].project(surface_position(p.geometry, lifted->surface));
      EXPECT_LT((projected - q).norm(), 3.0f + 0.75f);
    }
  }
  EXPECT_GT(snapped, 50);
  EXPECT_GT(dropped, 1000);
}

TEST_F(ClassicalOnRenders, AutoWithoutModelsRunsTheClassicalMatcherAndSaysWhy) {
  const auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  CorrespondenceRequest request;
  request.asset_is_quadruped = is_quadruped(p.asset);
  EXPECT_TRUE(request.asset_is_quadruped);
  const CorrespondenceResult r = find_correspondences(p.sources, p.targets, p.geometry, request, {});
  EXPECT_EQ(r.method, Method::kClassical);
  EXPECT_NE(r.reason.find("no SuperAnimal model"), std::string::npos) << r.reason;
  EXPECT_GE(r.total_pairs(), 8u * 50u);
}

TEST_F(ClassicalOnRenders, BadViewsAreRejectedWithTheProblemNamed) {
  auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  auto expect_error = [&](const std::vector<SourceView>& s, const std::vector<TargetView>& t, const char* what) {
    a3d::test::expect_invalid_argument(what, [&] { match_classical(s, t, p.geometry); });
  };
  expect_error(p.sources, {p.targets.begin(), p.targets.begin() + 7}, "8 source views but 7 target views");
  auto small = p.targets;
  cv::resize(small[3].image, small[3].image, cv::Size(128, 128));
  small[3].mask = cv::Mat();
  expect_error(p.sources, small, "view 3: target image is 128x128");
  auto empty_source = p.sources;
  empty_source[2].mask = cv::Mat(256, 256, CV_8UC1, cv::Scalar(0));
  expect_error(empty_source, p.targets, "view 2: source mask is empty");
  auto empty_target = p.targets;
  empty_target[5].mask = cv::Mat(256, 256, CV_8UC1, cv::Scalar(0));
  expect_error(p.sources, empty_target, "view 5: target mask is empty");
  auto blank_target = p.targets;
  blank_target[1].mask = cv::Mat();
  blank_target[1].image = cv::Mat(256, 256, CV_8UC4, cv::Scalar(255, 255, 255, 255));
  expect_error(p.sources, blank_target, "view 1: target has no foreground");
  auto bad_ids = p.sources;
  bad_ids[0].triangle_ids = cv::Mat(256, 256, CV_32FC1, cv::Scalar(0));
  expect_error(bad_ids, p.targets, "view 0: triangle-id buffer must be CV_32SC1");
  auto small_target_mask = p.targets;
  cv::resize(small_target_mask[6].mask, small_target_mask[6].mask, cv::Size(200, 256), 0, 0, cv::INTER_NEAREST);
  expect_error(p.sources, small_target_mask, "view 6: target mask is 200x256 but the render is 256x256");
  expect_error({}, {}, "no source views");
  // The entry point checks the views before any method runs, whichever is requested.
  CorrespondenceRequest request;
  for (const Method method : {Method::kAuto, Method::kClassical}) {
    request.method = method;
    SCOPED_TRACE(to_string(method));
    test::expect_invalid_argument("8 source views but 3 target views", [&] {
      find_correspondences(p.sources, {p.targets.begin(), p.targets.begin() + 3}, p.geometry, request, {});
    });
  }
}


TEST_F(ClassicalOnRenders, AkazeMatchesThatDoNotLiftAreTheSpecsDegenerateAnchors) {
  // Why about one AKAZE match in ten does not lift (the SIFT pin above): no keypoint falls off the
  // silhouette; the ones dropped sit on triangles the lifting rejects as anchors (docs/keypoints.md,
  // "Lifting": under 0.5 px² on screen or seen grazing), which AKAZE's small-scale detections near folds hit more.
  const auto p = pair(asset::make_sample_asset(), "walk", 0.25f);
  LiftOptions accept_degenerate;
  accept_degenerate.min_screen_area_px2 = 0;
  accept_degenerate.min_facing = 0;
  size_t total = 0, lifted_total = 0;
  for (size_t v = 0; v < p.sources.size(); ++v) {
    const auto matches =
        match_images(p.sources[v].colour, p.sources[v].mask, p.targets[v].image, p.targets[v].mask, {});
    for (const ImageMatch& m : matches) {
      ++total;
      if (lift_to_surface(p.sources[v], p.geometry, m.source_px)) {
        ++lifted_total;
        continue;
      }
      const auto anyway = lift_to_surface(p.sources[v], p.geometry, m.source_px, accept_degenerate);
      ASSERT_TRUE(anyway) << "view " << v << ": a match at " << m.source_px.transpose() << " is off the surface";
      EXPECT_EQ(anyway->snap_distance_px, 0.0f);
      const render::Camera& camera = p.cameras[v];
      const uint32_t* tri = &p.geometry.indices[3 * anyway->surface.triangle];
      const Eigen::Vector3f a = p.geometry.vertices[tri[0]], b = p.geometry.vertices[tri[1]], c = p.geometry.vertices[tri[2]];
      const Eigen::Vector2f pa = camera.project(a), pb = camera.project(b), pc = camera.project(c);
      const float area = 0.5f * std::abs((pb - pa).x() * (pc - pa).y() - (pb - pa).y() * (pc - pa).x());
      const Eigen::Vector3f normal = (b - a).cross(c - a).normalized();
      const Eigen::Vector3f ray = (surface_position(p.geometry, anyway->surface) - camera.position()).normalized();
      EXPECT_TRUE(area < 0.5f || std::abs(normal.dot(ray)) < 0.1f)
          << "view " << v << ": area " << area << " px², facing " << std::abs(normal.dot(ray));
    }
  }
  EXPECT_GT(lifted_total, 0.9 * total) << lifted_total << " of " << total;
}

}  // namespace
}  // namespace a3d::keypoints
