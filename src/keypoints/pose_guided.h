// Pose-guided re-matching. Views are matched independently, so a view whose matches are wrong but
// agree with each other (repeated atlas patches, mirrored wings), or too few to grow from, cannot
// tell. The multi-view pose solve, shared over all views and robust, is dominated by the good
// views; its pose predicts, for every source pixel, where that surface point lands in each target.
// Re-matching a view against that prediction drops the matches that disagree with it and searches
// for new ones by correlation in small windows centred at the predicted positions, so a sparse or
// wrong view gets a basis from the other views.
//
// This module knows nothing of poses or cameras: the caller (the pipeline) turns its solve into a
// DensePrediction per view.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"
#include "keypoints/lifting.h"
#include "keypoints/local_consistency.h"

namespace a3d::keypoints {

// Where each source pixel's surface point (the id buffer's point at the pixel centre) is
// predicted in the target view, in target pixels (camera.h convention).
struct DensePrediction {
  cv::Mat target_px;  // CV_32FC2, the source render's size; NaN where there is no prediction
  // CV_8UC1, non-zero where the predicted point is also visible in the target (not hidden by
  // another part under the predicted pose): only there are new matches searched for.
  cv::Mat visible;
};

// How well the solved pose fits near a surface point, seen by the other views: a match of another
// view at its anchor's rest-pose position (neighbourhood_of) with its distance from its own
// prediction. A prediction is only trusted where the other views' matches nearby agree with the
// pose: where they do not (a limb the solve got wrong) or there are none (a part only this view
// sees), the pose is not known well enough to overrule this view's matches.
struct PoseEvidence {
  Eigen::Vector3f where{0, 0, 0};
  float residual_px = 0;
};

struct PoseGuidedOptions {
  // Matches farther than this from their prediction are dropped, and new matches are searched
  // for within it. In pixels of the view itself (the caller derives it from the solve's residual
  // scale; see the pipeline's rematch_radius_px).
  float radius_px = 6.0f;
  // Candidate grid, correlation and texture floors as in guided matching (guided_matching.h):
  // pixel sizes in pixels of a 256-px view.
  float grid_step_px = 2.0f;
  int patch_radius_px = 5;
  float min_ncc = 0.9f;
  float min_peak_margin = 0.1f;
  float min_patch_contrast = 6.0f;
  float min_corner_gradient = 1.0f;
  bool colour = true;
  // Evidence near a point: the other views' matches within this reach of it on the rest-pose
  // surface (the guided-matching reach, in pixels of the source view at the point's depth; in
  // source pixels when there is no geometry); at
  // least `min_evidence` of them with a median residual within the radius make it trusted.
  float evidence_reach_px = 24.0f;
  int min_evidence = 3;
  // The two halves of re-matching, separable for measurement: dropping the far matches, and
  // searching for new ones around the predictions.
  bool reject = true;
  bool add = true;
  // Verify the union of the kept and the new matches with the local-affine rule (local_consistency.h).
  bool verify_locally = true;
};

// What re-matching did in one view, for logs and the benchmark.
struct RematchCounts {
  int kept = 0, rejected = 0, untrusted = 0, added = 0, after_verification = 0;
};

// One view re-matched: the matches of `matches` farther than the radius from their prediction are
// dropped where the prediction is trusted (see PoseEvidence; `evidence` = nullptr trusts it
// everywhere), and new correlation matches are searched for around the trusted, visible
// predictions; the union is verified. Matches at source pixels without a prediction are kept
// (nothing says they are wrong); a match whose point the prediction hides is judged by its
// predicted position all the same. Deterministic. Throws
// kInvalidArgument for a prediction of the wrong size or type, or a radius that is not positive.
std::vector<Correspondence> rematch_with_prediction(const SourceView& source, const cv::Mat& target_image,
                                                    const cv::Mat& target_mask, const SourceGeometry& geometry,
                                                    const std::vector<Correspondence>& matches,
                                                    const DensePrediction& prediction,
                                                    const std::vector<PoseEvidence>* evidence,
                                                    const PoseGuidedOptions& options = {},
                                                    const LocalConsistencyOptions& local = {},
                                                    const LiftOptions& lift = {},
                                                    RematchCounts* counts = nullptr);

}  // namespace a3d::keypoints
