// The classical matcher (no weights): SIFT or AKAZE features of the source render and the target
// image, restricted to both foreground masks, matched with Lowe's ratio test in both directions
// and a mutual-best check. Meant for targets that show the same textured asset (renders of other
// poses, photos of a printed model); generated images with new texture detail need the feature or
// keypoint methods.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "keypoints/correspondence.h"
#include "keypoints/flow_seeds.h"
#include "keypoints/guided_matching.h"
#include "keypoints/lifting.h"
#include "keypoints/local_consistency.h"
#include "keypoints/texture_twins.h"

namespace a3d::keypoints {

struct ClassicalOptions {
  enum class Detector { kSift, kAkaze };
  // Defaults chosen by measurement on render → animation-frame pairs of the textured assets
  // (benchmarks/keypoints/REPORT.md): AKAZE with a lower threshold than OpenCV's 0.001 and a loose
  // ratio find more true matches than SIFT, and the local verification removes the extra outliers.
  Detector detector = Detector::kAkaze;
  float ratio = 0.9f;         // Lowe's ratio: best distance < ratio × second best, both ways
  bool mutual = true;         // keep a pair only if each is the other's best match
  float upscale = 3.0f;       // detect on images enlarged by this factor (small renders)
  int max_features = 0;       // per image, 0 = unlimited
  float akaze_threshold = 0.0003f;  // AKAZE detector response threshold
  int target_mask_dilate_px = 1;  // tolerance for target points on the silhouette edge
  // Geometric verification fit for a pose change (local_consistency.h): each lifted match must
  // agree with the local affine of its nearest matches on the rest-pose surface.
  bool verify_locally = true;
  LocalConsistencyOptions local;
  // Densification after verification (guided_matching.h; needs verify_locally): each round adds
  // NCC matches predicted by the verified matches' local affine maps, then verifies all again.
  GuidedMatchingOptions guided;
  // Dense seeds from optical flow (flow_seeds.h) for views the detector leaves sparse: when a
  // view has fewer than `flow_below_verified` verified detector matches (≤ 0: every view), the seeds
  // are added and verified together with the detector's matches, and the verified seeds are kept
  // as matches (guided matching then grows from all of them). Where the detector found enough,
  // the seeds' extra matches measured no better and sometimes worse (REPORT.md).
  bool flow_seeds = true;
  int flow_below_verified = 30;
  FlowSeedOptions flow;
  // Matches that found the right texel on the wrong one of two surfaces sharing it (mirrored or
  // repeated parts) are re-anchored on the twin that explains them (texture_twins.h). Needs the
  // geometry's texture mapping (source_geometry fills it); without it nothing changes.
  TwinResolutionOptions twins;
  LiftOptions lift;
};

// A match between two images, in image pixels (camera.h convention).
struct ImageMatch {
  Eigen::Vector2f source_px, target_px;
  float ratio = 1;  // best / second-best descriptor distance (smaller = more distinctive)
};

// Matches two images of the same size restricted to their masks (CV_8UC1, non-zero = use).
std::vector<ImageMatch> match_images(const cv::Mat& source, const cv::Mat& source_mask,
                                     const cv::Mat& target, const cv::Mat& target_mask,
                                     const ClassicalOptions& options = {});

// The method over all views: matches per view, lifts the source side onto the mesh.
// Confidence = 1 − ratio. Validates the views first (validate_views). With `verify_locally`,
// neighbourhoods are measured on the rest-pose surface when geometry is given, else in the render.
std::vector<ViewCorrespondences> match_classical(const std::vector<SourceView>& sources,
                                                 const std::vector<TargetView>& targets,
                                                 const SourceGeometry& geometry,
                                                 const ClassicalOptions& options = {});

}  // namespace a3d::keypoints
