// Guided matching: turns a few dozen verified matches of a view into many. Every verified set
// gives, around each point of the surface, a local affine map source → target (the model the
// local verification fits). For each textured source pixel not yet matched, that map predicts
// where it lands in the target; the source patch, warped by the map, is searched for only in a
// small window there by normalised cross-correlation, and the sub-pixel peak is kept only when it
// is strong and distinctive. The small window is what keeps the inlier ratio high: a repeated
// texture elsewhere in the image is never a candidate.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"
#include "keypoints/lifting.h"
#include "keypoints/local_consistency.h"

namespace a3d::keypoints {

struct GuidedMatchingOptions {
  // Pixel sizes are in pixels of a 256-px view and scale with the view.
  int rounds = 2;                    // densify, re-verify, densify again from the larger set; 0 = off
  float grid_step_px = 2.0f;         // spacing of the candidate source pixels
  int patch_radius_px = 5;           // NCC patch of (2r + 1)² target pixels
  int search_radius_px = 5;          // window half-size around the predicted position
  float min_ncc = 0.9f;              // correlation the peak must reach
  float min_peak_margin = 0.1f;      // over the best other local maximum of the window
  float min_patch_contrast = 6.0f;   // grey-level standard deviation of the source patch (0–255)
  // √(smaller eigenvalue) of the patch's mean structure tensor, grey levels per pixel: a patch
  // with only an edge fixes no position along it.
  float min_corner_gradient = 1.0f;
  float max_reach_px = 24.0f;        // the nearest verified match may be at most this far away
  bool colour = true;                // correlate RGB patches (else grey)
};

// One view's new matches (not including `verified`), lifted onto the mesh. `verified` are the
// view's verified correspondences; neighbourhoods on the rest-pose surface when `geometry` is
// given (else in the render). Deterministic.
std::vector<Correspondence> guided_matches(const SourceView& source, const cv::Mat& target_image,
                                           const cv::Mat& target_mask, const SourceGeometry& geometry,
                                           const std::vector<Correspondence>& verified,
                                           const GuidedMatchingOptions& options = {},
                                           const LocalConsistencyOptions& local = {},
                                           const LiftOptions& lift = {});

// The source pixels already matched, within `radius` of a match's source point (CV_8UC1, `size`):
// guided matching and re-matching search for new matches only elsewhere.
cv::Mat matched_pixels(const std::vector<Correspondence>& matches, cv::Size size, int radius);

// Where nearness is measured for verification and guidance: the anchor's rest-pose position with
// geometry (parts that overlap in the image stay apart), else the source pixel.
Eigen::Vector3f neighbourhood_of(const Correspondence& c, const SourceGeometry& geometry);

// Verification inputs for correspondences, with their neighbourhoods as above.
std::vector<MatchForVerification> for_verification(const std::vector<Correspondence>& pairs,
                                                   const SourceGeometry& geometry);

// The correspondences that pass the local-affine verification (local_consistency.h), in their order.
std::vector<Correspondence> locally_verified(std::vector<Correspondence> pairs, const SourceGeometry& geometry,
                                             int view_size, const LocalConsistencyOptions& local);

}  // namespace a3d::keypoints
