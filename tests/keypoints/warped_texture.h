// A crafted matching scene for the keypoint tests: a smooth random texture (blobs a few pixels
// wide, like a texture seen at render resolution) moved by a known similarity, inside a 24-px
// border that is "surface" (one triangle, no geometry, so neighbourhoods are measured in the
// render). The truth maps source pixels to target pixels in camera.h's convention.
#pragma once

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "keypoints/correspondence.h"
#include "keypoints/local_consistency.h"

namespace a3d::keypoints::test {

inline constexpr int kSceneSize = 256;

struct WarpedTexture {
  SourceView source;
  cv::Mat target, target_mask;
  LocalAffine truth;  // source px → target px
};

inline cv::Mat smooth_texture(unsigned seed) {
  cv::Mat coarse(kSceneSize / 8, kSceneSize / 8, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(coarse, cv::RNG::UNIFORM, 0, 256);
  cv::Mat fine;
  cv::resize(coarse, fine, cv::Size(kSceneSize, kSceneSize), 0, 0, cv::INTER_CUBIC);
  return fine;
}

// The texture of `seed` rotated by `degrees` and scaled by `scale` about the image centre, then
// shifted by `shift` px.
inline WarpedTexture warped_texture(unsigned seed, float degrees, float scale, const Eigen::Vector2f& shift) {
  WarpedTexture s;
  s.source.colour = smooth_texture(seed);
  s.source.mask = cv::Mat(kSceneSize, kSceneSize, CV_8UC1, cv::Scalar(0));
  s.source.mask(cv::Rect(24, 24, kSceneSize - 48, kSceneSize - 48)).setTo(255);
  s.source.triangle_ids = cv::Mat(kSceneSize, kSceneSize, CV_32SC1, cv::Scalar(-1));
  s.source.triangle_ids.setTo(0, s.source.mask);
  s.source.barycentrics = cv::Mat(kSceneSize, kSceneSize, CV_32FC2, cv::Scalar(0.25f, 0.25f));
  s.source.camera.width = s.source.camera.height = kSceneSize;
  const float a = degrees * 3.14159265f / 180.0f;
  const Eigen::Vector2f centre(kSceneSize / 2.0f, kSceneSize / 2.0f);
  Eigen::Matrix2f linear;
  linear << scale * std::cos(a), -scale * std::sin(a), scale * std::sin(a), scale * std::cos(a);
  s.truth.leftCols<2>() = linear;
  s.truth.col(2) = centre + shift - linear * centre;
  // OpenCV works on pixel indices; camera.h pixel centres are at index + 0.5.
  const Eigen::Vector2f index_shift =
      s.truth.col(2) + (linear - Eigen::Matrix2f::Identity()) * Eigen::Vector2f(0.5f, 0.5f);
  const cv::Matx23d to_target(linear(0, 0), linear(0, 1), index_shift.x(), linear(1, 0), linear(1, 1),
                              index_shift.y());
  cv::warpAffine(s.source.colour, s.target, to_target, s.source.colour.size(), cv::INTER_LINEAR,
                 cv::BORDER_REPLICATE);
  cv::warpAffine(s.source.mask, s.target_mask, to_target, s.source.colour.size(), cv::INTER_NEAREST);
  return s;
}

}  // namespace a3d::keypoints::test
