// Silhouette correspondences: where the render of the current pose and a target's foreground
// disagree, pairs that pull the render's silhouette onto the target's (one step of a 2D ICP).
//
// A render pixel that lies outside the target's mask is paired with the nearest target pixel; a
// target pixel that the render leaves uncovered is paired with the nearest render pixel's surface
// point. Both are guesses that are right in direction and shrink as the silhouettes meet, so they
// carry a low confidence and are rebuilt from every new pose; they need no texture and work on
// generated targets as on renders (the mask comes from the target's flat background).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"

namespace a3d::keypoints {

struct SilhouetteOptions {
  int stride_px = 4;            // disagreeing pixels are sampled on this grid
  float min_distance_px = 1.5f; // closer than this the silhouettes agree (rasterisation noise)
  float max_distance_px = 48;   // further than this the nearest pixel says little about the match
  float confidence = 0.25f;     // each pair's weight, against 1 for a verified match
};

// Per view of `renders` (the current pose, with id buffers), the pairs against `target_masks`
// (CV_8UC1, non-zero = foreground, the render's size). Throws kInvalidArgument on mismatched sizes.
std::vector<ViewCorrespondences> silhouette_correspondences(const std::vector<SourceView>& renders,
                                                            const std::vector<cv::Mat>& target_masks,
                                                            const SilhouetteOptions& options = {});

}  // namespace a3d::keypoints
