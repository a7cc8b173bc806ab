#include "keypoints/texture.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "keypoints/masks.h"

namespace a3d::keypoints {

TextureMeasure::TextureMeasure(const cv::Mat& grey, int patch_radius) : radius_(patch_radius) {
  cv::integral(grey, sum_, sqsum_, CV_64F, CV_64F);
  cv::Mat gx, gy;
  cv::Sobel(grey, gx, CV_32F, 1, 0, 3, 1.0 / 8.0);
  cv::Sobel(grey, gy, CV_32F, 0, 1, 3, 1.0 / 8.0);
  const cv::Size box(2 * patch_radius + 1, 2 * patch_radius + 1);
  cv::boxFilter(gx.mul(gx), gxx_, CV_32F, box);
  cv::boxFilter(gy.mul(gy), gyy_, CV_32F, box);
  cv::boxFilter(gx.mul(gy), gxy_, CV_32F, box);
}

TextureMeasure TextureMeasure::of_colour(const cv::Mat& rgb_or_rgba, int patch_radius) {
  cv::Mat grey;
  to_gray(rgb_or_rgba).convertTo(grey, CV_32F);
  return TextureMeasure(grey, patch_radius);
}

float TextureMeasure::contrast(int x, int y) const {
  // The box is clipped to the image, so patches at the border are measured on what exists.
  const int x0 = std::max(0, x - radius_), y0 = std::max(0, y - radius_);
  const int x1 = std::min(sum_.cols - 1, x + radius_ + 1), y1 = std::min(sum_.rows - 1, y + radius_ + 1);
  const auto box = [&](const cv::Mat& m) {
    return m.at<double>(y1, x1) - m.at<double>(y0, x1) - m.at<double>(y1, x0) + m.at<double>(y0, x0);
  };
  const double n = double((x1 - x0) * (y1 - y0));
  const double mean = box(sum_) / n;
  return static_cast<float>(std::sqrt(std::max(0.0, box(sqsum_) / n - mean * mean)));
}

float TextureMeasure::corner_gradient(int x, int y) const {
  const float a = gxx_.at<float>(y, x), b = gxy_.at<float>(y, x), c = gyy_.at<float>(y, x);
  const float half_trace = 0.5f * (a + c), root = std::sqrt(0.25f * (a - c) * (a - c) + b * b);
  return std::sqrt(std::max(0.0f, half_trace - root));
}

}  // namespace a3d::keypoints
