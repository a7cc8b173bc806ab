// Dense seeds for the classical matcher from optical flow. Sparse detectors find few distinctive
// points on smooth texture (fur seen end-on), and guided matching cannot grow from a view with a
// handful of verified matches. DIS optical flow between the masked source render and the target
// needs no seeds: every source pixel on a grid gets a target position, kept only where the flow
// back from the target returns to it. The seeds then go through the same local-affine
// verification as the detector's matches.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"
#include "keypoints/lifting.h"

namespace a3d::keypoints {

struct FlowSeedOptions {
  // Pixel sizes are in pixels of a 256-px view and scale with the view.
  float grid_step_px = 4.0f;            // spacing of the source pixels that become seeds
  float max_round_trip_px = 1.0f;       // |forward(p) + backward(p + forward(p))| allowed
  // Optional texture floors as in guided matching (grey-level spread and √λ_min of the structure
  // tensor of the (2r+1)² patch). Off by default: on the Fox's smooth fur guided matching's
  // floors (6 and 1) left a third of the seeds and fewer views on target; the round trip and
  // the local-affine verification are what filter the seeds (REPORT.md).
  int patch_radius_px = 5;
  float min_patch_contrast = 0.0f;
  float min_corner_gradient = 0.0f;
  float upscale = 2.0f;                 // flow computed on images enlarged by this factor
};

// One view's seeds, lifted onto the mesh, confidence 1 − round-trip error / allowed error.
// `target_mask` restricts where seeds may land. Deterministic.
std::vector<Correspondence> flow_seeds(const SourceView& source, const cv::Mat& target_image,
                                       const cv::Mat& target_mask, const SourceGeometry& geometry,
                                       const FlowSeedOptions& options = {}, const LiftOptions& lift = {});

}  // namespace a3d::keypoints
