// Small image helpers shared by the matchers: target foreground masks and colour conversion.
#pragma once

#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"

namespace a3d::keypoints {

// Targets are generated on a flat background: its colour is the median of the image border, and
// a pixel is foreground when any channel differs from it by more than `tolerance`. The result is
// cleaned by a 3×3 opening so isolated noise pixels do not count.
cv::Mat foreground_from_background(const cv::Mat& rgb_or_rgba, int tolerance = 12);

// The target's mask: the given one, or the background-derived one. Throws kInvalidArgument
// naming the view when the result is empty.
cv::Mat target_mask(const TargetView& target, size_t view);

// 8-bit single-channel luminance of an RGB or RGBA image.
cv::Mat to_gray(const cv::Mat& rgb_or_rgba);

// 8-bit 3-channel RGB (alpha dropped).
cv::Mat to_rgb(const cv::Mat& rgb_or_rgba);

// The mask grown by `radius` pixels (0 = unchanged copy).
cv::Mat dilate_mask(const cv::Mat& mask, int radius);

// Pixels whose whole (2·radius + 1)² patch lies on the surface (triangle id ≥ 0): a patch that
// mixes in background would be compared against whatever lies behind the target.
cv::Mat patches_on_surface(const cv::Mat& triangle_ids, int radius);

// The checks every per-view matching step makes of its input (`who` starts the message): a
// CV_32SC1 triangle-id buffer of the render's size, and a target image and CV_8UC1 mask of that
// size. Throws kInvalidArgument.
void check_view_pair(const char* who, const SourceView& source, const cv::Mat& target_image,
                     const cv::Mat& target_mask);

}  // namespace a3d::keypoints
