// Which source pixels carry texture that pins a position: the (2r+1)² patch around the pixel has
// a grey-level spread and, through the smaller eigenvalue of its structure tensor, gradients in
// two directions (an edge alone lets a match slide along it). Shared by guided matching and the
// flow seeds so both use one definition.
#pragma once

#include <opencv2/core.hpp>

namespace a3d::keypoints {

class TextureMeasure {
 public:
  // `grey` is CV_32FC1 in grey levels (0–255).
  TextureMeasure(const cv::Mat& grey, int patch_radius);
  // The measure of an RGB or RGBA image's luminance (a render's colour buffer).
  static TextureMeasure of_colour(const cv::Mat& rgb_or_rgba, int patch_radius);
  float contrast(int x, int y) const;        // grey-level standard deviation of the patch
  float corner_gradient(int x, int y) const; // √λ_min of the patch's mean structure tensor, levels/px
  bool textured(int x, int y, float min_contrast, float min_corner_gradient) const {
    return contrast(x, y) >= min_contrast && corner_gradient(x, y) >= min_corner_gradient;
  }

 private:
  int radius_;
  cv::Mat sum_, sqsum_, gxx_, gyy_, gxy_;
};

}  // namespace a3d::keypoints
