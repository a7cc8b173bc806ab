// The one interface between correspondence finding and the pose solve: per view, a list of
// (point on the mesh surface, where it should appear in the target image, how much to trust it).
//
// Every method (SuperAnimal keypoints, diffusion/DINOv2 features, the classical SIFT matcher)
// takes the same inputs — the rest-pose source renders with their id buffers and masks, and the
// target images of the same cameras — and returns exactly this. The solver (src/solve) consumes
// `ViewCorrespondences` and never looks at how they were found.
//
// Pixels follow src/render/camera.h: (0,0) is the top-left corner of the top-left pixel, rows grow
// downwards, pixel (i, j) covers [i, i+1) × [j, j+1) and its centre is (i + 0.5, j + 0.5).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "asset/model.h"
#include "render/camera.h"
#include "render/renderer.h"

namespace a3d::keypoints {

// One rest-pose render of the source asset, as the rasteriser produced it.
struct SourceView {
  cv::Mat colour;        // CV_8UC4 RGBA or CV_8UC3 RGB (not BGR), H × W
  cv::Mat mask;          // CV_8UC1, non-zero = foreground, H × W
  cv::Mat triangle_ids;  // CV_32SC1 triangle index (SurfacePoint::triangle), −1 = background, H × W
  cv::Mat barycentrics;  // CV_32FC2: (b1, b2) of asset::SurfacePoint at the pixel centre, H × W
  render::Camera camera; // the exact camera of the render (sub-pixel lifting, degeneracy tests)
};

// A SourceView from the renderer's output for one camera (shares the buffers, no copy).
SourceView source_view(const render::ViewImages& render, const render::Camera& camera);
std::vector<SourceView> source_views(const std::vector<render::ViewImages>& renders,
                                     const std::vector<render::Camera>& cameras);

// The geometry the source views were rendered from, in the space the cameras look at (rest-pose
// skinned vertices after the unit-cube framing). Optional: with it, lifting refines barycentrics
// by casting the ray through the exact sub-pixel keypoint and rejects degenerate anchors
// (docs/keypoints.md, "Lifting"); without it the id buffer's pixel-centre values are used.
struct SourceGeometry {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<uint32_t> indices;  // 3 per triangle, indexed like SurfacePoint::triangle
  // Where each triangle samples its colour texture, so that surfaces sharing texture can be told
  // apart (texture_twins.h): texture coordinates per vertex (TEXCOORD_0) and, per triangle, the
  // base-colour texture it samples through them (−1 = untextured). Both empty when nothing is.
  std::vector<Eigen::Vector2f> texcoords;
  std::vector<int> triangle_texture;
  bool empty() const { return vertices.empty() || indices.empty(); }
};

// The geometry of `asset` skinned to `pose`, in the cameras' space (`framing` applied), with its
// colour-texture mapping: what the source views were rendered from when `pose` is the rest pose.
SourceGeometry source_geometry(const asset::Asset& asset, const asset::Pose& pose, const render::Framing& framing);

// One target image (generated, photographed or rendered) seen through the same camera as the
// source view of the same index, at the same size.
struct TargetView {
  cv::Mat image;  // CV_8UC4 RGBA or CV_8UC3 RGB, H × W
  cv::Mat mask;   // CV_8UC1 foreground, H × W; empty = derive it from the background colour
};

struct Correspondence {
  asset::SurfacePoint surface;     // the anchor on the mesh (triangle + (b1, b2))
  Eigen::Vector2f target_px{0, 0}; // where the anchor should project in the target image
  float confidence = 0;            // in [0, 1]; the solver's residual weight
  std::string name;                // detector keypoint name ("left_eye"), empty for features
  // Diagnostics, not needed by the solver: where the anchor projects in the rest-pose source
  // render (the keypoint after snapping onto the silhouette), and how far it was snapped.
  Eigen::Vector2f source_px{0, 0};
  float snap_distance_px = 0;
};

struct ViewCorrespondences {
  int view = 0;  // index into the request's views
  std::vector<Correspondence> pairs;
};

enum class Method { kAuto, kSuperAnimal, kFeatures, kClassical };
std::string_view to_string(Method method);
Method parse_method(std::string_view name);  // "auto", "superanimal", "features", "classical"

struct CorrespondenceResult {
  Method method = Method::kClassical;  // the method that actually ran (never kAuto)
  std::string reason;                  // why this method was chosen, one line
  std::vector<ViewCorrespondences> views;  // one per input view, in order
  size_t total_pairs() const;
};

// Checks a request's views: same non-zero count of source and target views, every image of a
// view pair the same size, buffer types as documented above, no source mask empty.
// Throws a3d::Error (kInvalidArgument) naming the view and the problem.
void validate_views(const std::vector<SourceView>& sources, const std::vector<TargetView>& targets);

}  // namespace a3d::keypoints
