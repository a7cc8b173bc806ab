// Pose-guided re-matching on a real render → animation-frame pair, wired as the pipeline wires it
// (pipeline/tail.h): match, solve robustly over all views, predict every source pixel with
// the solved pose, re-match each view against the prediction. No truth enters the stage; the
// truth only scores the result.
#include <gtest/gtest.h>

#include <memory>
#include <string>

#include "asset/gltf_io.h"
#include "keypoints/classical.h"
#include "pipeline/tail.h"
#include "render_pairs.h"
#include "support/test_support.h"

namespace a3d::keypoints {
namespace {

// The stage as the pipeline runs it, on one pair; per view the re-matched set and its counts.
struct Rematched {
  test::RenderPair pair;
  std::vector<ViewCorrespondences> views;
  std::vector<RematchCounts> counts;
};

Rematched rematch_pair(const std::string& asset, const std::string& clip, float time) {
  const auto renderer = render::Renderer::create();
  Rematched r{test::make_render_pair(*renderer, asset::load_asset_file(test::shared_path("assets/" + asset)), clip, time),
              {}, {}};
  const test::RenderPair& p = r.pair;
  pipeline::ArticulateOptions options;
  const ClassicalOptions& classical = options.keypoints.classical;
  const auto matched = match_classical(p.sources, p.targets, p.geometry, classical);
  const auto solved = pipeline::solve_correspondences(p.asset, p.framing, p.cameras, matched, options.loss_scales_px,
                                                      options.solve);
  const double radius = pipeline::rematch_radius_px(solved, options.rematch);
  EXPECT_GE(radius, options.rematch.min_radius_px);
  const auto predictions = pipeline::predict_source_pixels(*renderer, p.asset, p.framing, p.cameras, p.sources, solved,
                                                           options.render, options.rematch.visibility_tolerance_px);
  r.views = pipeline::rematch_views(p.sources, p.targets, p.geometry, matched, predictions, radius, options.rematch,
                                    classical, &r.counts);
  EXPECT_EQ(r.views.size(), p.cameras.size());
  EXPECT_EQ(r.counts.size(), p.cameras.size());
  return r;
}

TEST(PoseGuidedOnRenders, KhronosFoxSurveyLateFrameReachesThePerViewTargetInEveryView) {
  // Fox Survey at 3.0 s: the matcher alone leaves view 1 at 98 matches with 71 % within 3 px
  // (benchmarks/keypoints/REPORT.md); the solve over all eight views predicts it well enough to
  // reject the wrong ones.
  const Rematched r = rematch_pair("khronos/Fox.glb", "Survey", 3.0f);
  test::expect_views_on_target(r.pair, r.views);
  int rejected = 0;
  for (const auto& c : r.counts) rejected += c.rejected;
  EXPECT_GT(rejected, 0);
}

TEST(PoseGuidedOnRenders, KhronosFoxWalkFrameKeepsEveryViewOnTarget) {
  // The pair whose view 5 was marginal (0.81): re-matching must not cost it a view.
  const Rematched r = rematch_pair("khronos/Fox.glb", "Walk", 0.3f);
  test::expect_views_on_target(r.pair, r.views);
}

}  // namespace
}  // namespace a3d::keypoints
