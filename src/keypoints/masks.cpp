#include "keypoints/masks.h"

#include <algorithm>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace a3d::keypoints {

cv::Mat to_rgb(const cv::Mat& image) {
  if (image.type() == CV_8UC3) return image;
  if (image.type() != CV_8UC4) invalid_argument("expected an 8-bit RGB or RGBA image, got OpenCV type {}", image.type());
  cv::Mat rgb;
  cv::cvtColor(image, rgb, cv::COLOR_RGBA2RGB);
  return rgb;
}

cv::Mat to_gray(const cv::Mat& image) {
  cv::Mat gray;
  cv::cvtColor(to_rgb(image), gray, cv::COLOR_RGB2GRAY);
  return gray;
}

cv::Mat dilate_mask(const cv::Mat& mask, int radius) {
  if (radius <= 0) return mask.clone();
  cv::Mat out;
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * radius + 1, 2 * radius + 1));
  cv::dilate(mask, out, kernel);
  return out;
}

cv::Mat patches_on_surface(const cv::Mat& triangle_ids, int radius) {
  cv::Mat near_background;
  cv::dilate(triangle_ids < 0, near_background,
             cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * radius + 1, 2 * radius + 1)));
  return near_background == 0;
}

void check_view_pair(const char* who, const SourceView& source, const cv::Mat& target_image,
                     const cv::Mat& target_mask) {
  if (source.triangle_ids.type() != CV_32SC1 || source.colour.size() != source.triangle_ids.size())
    invalid_argument("{}: the source needs a CV_32SC1 triangle-id buffer of its render's size", who);
  if (target_image.size() != source.colour.size() || target_mask.size() != source.colour.size() ||
      target_mask.type() != CV_8UC1)
    invalid_argument("{}: target image {}x{} and CV_8UC1 mask {}x{} must match the {}x{} render", who,
                     target_image.cols, target_image.rows, target_mask.cols, target_mask.rows, source.colour.cols,
                     source.colour.rows);
}

cv::Mat foreground_from_background(const cv::Mat& image, int tolerance) {
  const cv::Mat rgb = to_rgb(image);
  std::vector<uint8_t> border[3];
  auto take = [&](int x, int y) {
    const cv::Vec3b p = rgb.at<cv::Vec3b>(y, x);
    for (int c = 0; c < 3; ++c) border[c].push_back(p[c]);
  };
  for (int x = 0; x < rgb.cols; ++x) take(x, 0), take(x, rgb.rows - 1);
  for (int y = 1; y + 1 < rgb.rows; ++y) take(0, y), take(rgb.cols - 1, y);
  cv::Vec3b background;
  for (int c = 0; c < 3; ++c) {
    auto mid = border[c].begin() + border[c].size() / 2;
    std::nth_element(border[c].begin(), mid, border[c].end());
    background[c] = *mid;
  }
  cv::Mat mask(rgb.size(), CV_8UC1);
  for (int y = 0; y < rgb.rows; ++y) {
    for (int x = 0; x < rgb.cols; ++x) {
      const cv::Vec3b p = rgb.at<cv::Vec3b>(y, x);
      int diff = 0;
      for (int c = 0; c < 3; ++c) diff = std::max(diff, std::abs(int(p[c]) - int(background[c])));
      mask.at<uint8_t>(y, x) = diff > tolerance ? 255 : 0;
    }
  }
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
  return mask;
}

cv::Mat target_mask(const TargetView& target, size_t view) {
  cv::Mat mask = target.mask.empty() ? foreground_from_background(target.image) : target.mask;
  if (cv::countNonZero(mask) == 0)
    invalid_argument("view {}: target has no foreground (mask empty{})", view,
                     target.mask.empty() ? ", derived from the background colour" : "");
  return mask;
}

}  // namespace a3d::keypoints
