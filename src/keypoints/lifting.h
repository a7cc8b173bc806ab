// Render keypoint → surface anchor (docs/keypoints.md, "Lifting"): the pixel under a 2D point of a
// rest-pose render names a triangle and barycentrics; that anchor is what the solver skins.
#pragma once

#include <optional>

#include <Eigen/Core>

#include "keypoints/correspondence.h"

namespace a3d::keypoints {

struct LiftOptions {
  // Search radius for the nearest foreground pixel when a keypoint falls off the silhouette,
  // in pixels of a 256-px view; scaled with the view's size.
  float snap_radius_px = 3.0f;
  // With geometry: recompute barycentrics on the exact ray through the keypoint, and reject
  // anchors on triangles smaller than this on screen or seen this close to edge-on (|n·v|).
  bool refine_on_ray = true;
  float min_screen_area_px2 = 0.5f;
  float min_facing = 0.1f;
};

struct LiftedPoint {
  asset::SurfacePoint surface;
  Eigen::Vector2f source_px{0, 0};  // where the anchor projects in the render
  float snap_distance_px = 0;
};

// Lifts `keypoint_px` (render pixels) to the surface, or nothing when no foreground pixel lies
// within the snap radius or the anchor is degenerate.
std::optional<LiftedPoint> lift_to_surface(const SourceView& view, const SourceGeometry& geometry,
                                           const Eigen::Vector2f& keypoint_px,
                                           const LiftOptions& options = {});

// A correspondence from a lifted source point and where it should land in the target.
Correspondence make_correspondence(const LiftedPoint& lifted, const Eigen::Vector2f& target_px,
                                   float confidence);

// The 3D point of a surface anchor on `geometry`; throws kInvalidArgument for a triangle out of range.
Eigen::Vector3f surface_position(const SourceGeometry& geometry, const asset::SurfacePoint& point);

// The centre of the foreground pixel nearest to `px` within `radius` px (itself if it is
// foreground), read from the triangle-id buffer; nothing if there is none.
std::optional<Eigen::Vector2i> nearest_foreground_pixel(const cv::Mat& triangle_ids,
                                                        const Eigen::Vector2f& px, float radius);

}  // namespace a3d::keypoints
