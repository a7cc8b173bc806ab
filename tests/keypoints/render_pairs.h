// Real render → animation-frame pairs for the keypoint tests and benchmark: the source is the
// rest-pose render of an asset, the target the render of the same asset at a frame of one of its
// clips, through the same cameras. Both renders' surface buffers give the ground truth.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "asset/model.h"
#include "asset/pose.h"
#include "keypoints/correspondence.h"
#include "render/camera.h"
#include "render/renderer.h"

namespace a3d::test {

struct RenderPair {
  asset::Asset asset;
  asset::Pose target_pose;
  render::Framing framing;
  std::vector<render::Camera> cameras;
  std::vector<render::ViewImages> source_renders, target_renders;
  std::vector<keypoints::SourceView> sources;
  std::vector<keypoints::TargetView> targets;  // target renders' colour and mask
  keypoints::SourceGeometry geometry;            // rest pose, framed
  std::vector<Eigen::Vector3f> target_vertices;  // target pose, framed
};

// `clip` is matched by name or "|name" suffix (empty = the first clip); `time` in seconds on the clip's timeline.
RenderPair make_render_pair(render::Renderer& renderer, asset::Asset asset, const std::string& clip,
                            float time, int views = 8, int size = 256);

// Where a source anchor truly is in the target view: the projection of the surface point under
// the target pose, or nothing when the target render shows a different surface there (occluded).
std::optional<Eigen::Vector2f> true_target_position(const RenderPair& pair, int view,
                                                    const asset::SurfacePoint& point);

// Matches over all views, and how many lie within `tolerance_px` of their true target position.
struct InlierCount {
  size_t matches = 0, inliers = 0;
  double ratio() const { return matches > 0 ? double(inliers) / double(matches) : 0.0; }
};
InlierCount count_inliers(const RenderPair& pair, const std::vector<keypoints::ViewCorrespondences>& views,
                          float tolerance_px = 3.0f);

// The per-view target, as gtest expectations: one result per camera, and in each view
// (or only those in `only`) at least `min_matches` matches with `min_inliers` of them within 3 px.
void expect_views_on_target(const RenderPair& pair, const std::vector<keypoints::ViewCorrespondences>& views,
                            const std::vector<int>& only = {}, size_t min_matches = 50, double min_inliers = 0.8);

}  // namespace a3d::test
