#include "render_pairs.h"

#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "asset/animation.h"
#include "core/error.h"
#include "keypoints/lifting.h"

namespace a3d::test {
RenderPair make_render_pair(render::Renderer& renderer, asset::Asset asset, const std::string& clip_name,
                            float time, int views, int size) {
  RenderPair p;
  p.asset = std::move(asset);
  const asset::AnimationClip* clip = clip_name.empty() ? (p.asset.clips.empty() ? nullptr : &p.asset.clips[0])
                                                      : asset::find_clip(p.asset, clip_name);
  if (!clip) not_found("asset '{}' has no clip '{}'", p.asset.name, clip_name);
  const asset::Pose rest = asset::rest_pose(p.asset.tree);
  p.target_pose = asset::sample_clip(p.asset, *clip, time);
  const auto rest_vertices = asset::posed_vertices(p.asset, rest);
  p.framing = render::Framing::unit_cube(asset::bounds(rest_vertices));
  p.cameras = render::reference_views(views, size);
  p.source_renders = renderer.render(p.asset, rest, p.framing, p.cameras);
  p.target_renders = renderer.render(p.asset, p.target_pose, p.framing, p.cameras);
  p.sources = keypoints::source_views(p.source_renders, p.cameras);
  for (const auto& r : p.target_renders) p.targets.push_back({r.color, r.mask});
  p.geometry = keypoints::source_geometry(p.asset, rest, p.framing);
  p.target_vertices = keypoints::source_geometry(p.asset, p.target_pose, p.framing).vertices;
  return p;
}

std::optional<Eigen::Vector2f> true_target_position(const RenderPair& pair, int view, const asset::SurfacePoint& s) {
  keypoints::SourceGeometry posed{pair.target_vertices, pair.geometry.indices};
  const Eigen::Vector3f x = keypoints::surface_position(posed, s);
  const Eigen::Vector2f px = pair.cameras[view].project(x);
  asset::SurfacePoint seen;
  if (!pair.target_renders[view].surface_point(static_cast<int>(std::floor(px.x())),
                                               static_cast<int>(std::floor(px.y())), &seen))
    return std::nullopt;
  // A surface point of the target render that far from the anchor means the anchor is hidden
  // (0.03 units is about 6 pixels at 256 px in the unit-cube framing).
  if ((keypoints::surface_position(posed, seen) - x).norm() > 0.03f) return std::nullopt;
  return px;
}

InlierCount count_inliers(const RenderPair& pair, const std::vector<keypoints::ViewCorrespondences>& views,
                          float tolerance_px) {
  InlierCount count;
  for (const auto& v : views)
    for (const auto& c : v.pairs) {
      ++count.matches;
      const auto truth = true_target_position(pair, v.view, c.surface);
      if (truth && (*truth - c.target_px).norm() <= tolerance_px) ++count.inliers;
    }
  return count;
}

void expect_views_on_target(const RenderPair& pair, const std::vector<keypoints::ViewCorrespondences>& views,
                            const std::vector<int>& only, size_t min_matches, double min_inliers) {
  ASSERT_EQ(views.size(), pair.cameras.size()) << pair.asset.name;
  for (const keypoints::ViewCorrespondences& v : views) {
    if (!only.empty() && std::find(only.begin(), only.end(), v.view) == only.end()) continue;
    const InlierCount count = count_inliers(pair, {v});
    EXPECT_GE(v.pairs.size(), min_matches) << pair.asset.name << " view " << v.view;
    EXPECT_GE(count.ratio(), min_inliers) << pair.asset.name << " view " << v.view << ": " << count.inliers << " of "
                                          << v.pairs.size() << " within 3 px";
  }
}

}  // namespace a3d::test
