// The correlation step shared by guided matching and pose-guided re-matching: the source patch
// around a pixel, resampled into the target's frame by a local linear map, searched for by
// normalised cross-correlation in a small window around a predicted target position. The sub-pixel
// peak is returned only when it is strong, distinctive and not on the window's rim.
#pragma once

#include <optional>
#include <utility>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"

namespace a3d::keypoints {

struct PatchCorrelationOptions {
  // Pixel sizes are in pixels of a 256-px view and scale with the view.
  int patch_radius_px = 5;       // NCC patch of (2r + 1)² target pixels
  int search_radius_px = 5;      // window half-size around the predicted position
  float min_ncc = 0.9f;          // correlation the peak must reach
  float min_peak_margin = 0.1f;  // over the best other local maximum of the window
  bool colour = true;            // correlate RGB patches (else grey)
};

class PatchCorrelator {
 public:
  PatchCorrelator(const SourceView& source, const cv::Mat& target_image, const PatchCorrelationOptions& options);
  // Whether the whole search window around a predicted position lies inside the target image.
  bool fits(const Eigen::Vector2f& around) const {
    const float margin = static_cast<float>(r_ + w_ + 2);
    return around.x() >= margin && around.y() >= margin && around.x() <= target_.cols - margin &&
           around.y() <= target_.rows - margin;
  }
  // The sub-pixel correlation peak near `around` for source pixel `s` under `linear` (source →
  // target), with its score; nothing when the peak is weak, ambiguous or on the window's rim.
  std::optional<std::pair<Eigen::Vector2f, float>> locate(const Eigen::Vector2f& s, const Eigen::Matrix2f& linear,
                                                          const Eigen::Vector2f& around);

 private:
  PatchCorrelationOptions o_;
  int r_ = 1, w_ = 1;
  cv::Mat source_, target_, templ_, region_, scores_;
};

// The linear part of a map when it is a plausible local motion: not mirrored, not collapsed, not
// exploded (determinant in (0.1, 10)).
std::optional<Eigen::Matrix2f> plausible_linear(const Eigen::Matrix2f& linear);

}  // namespace a3d::keypoints
