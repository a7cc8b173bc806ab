#include "keypoints/silhouette.h"

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace a3d::keypoints {
namespace {

// For every pixel, the nearest pixel of `region` (non-zero), through OpenCV's labelled distance
// transform: each zero pixel of the inverted image is its own label, so a label names a pixel.
struct NearestPixel {
  cv::Mat distance;                    // CV_32FC1
  cv::Mat labels;                      // CV_32SC1
  std::vector<cv::Point> of_label;     // label → pixel
  explicit NearestPixel(const cv::Mat& region) {
    const cv::Mat outside = region == 0;  // distanceTransform measures to the nearest zero pixel
    cv::distanceTransform(outside, distance, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
    for (int y = 0; y < region.rows; ++y)
      for (int x = 0; x < region.cols; ++x) {
        if (!region.at<uint8_t>(y, x)) continue;
        const int label = labels.at<int32_t>(y, x);
        if (label >= static_cast<int>(of_label.size())) of_label.resize(label + 1, {-1, -1});
        of_label[label] = {x, y};
      }
  }
  cv::Point at(int x, int y) const {
    const int label = labels.at<int32_t>(y, x);
    return label >= 0 && label < static_cast<int>(of_label.size()) ? of_label[label] : cv::Point(-1, -1);
  }
};

cv::Vec2f pixel_centre(cv::Point p) { return {p.x + 0.5f, p.y + 0.5f}; }

}  // namespace

std::vector<ViewCorrespondences> silhouette_correspondences(const std::vector<SourceView>& renders,
                                                            const std::vector<cv::Mat>& target_masks,
                                                            const SilhouetteOptions& o) {
  if (renders.size() != target_masks.size())
    invalid_argument("silhouette pairs: {} renders for {} target masks", renders.size(), target_masks.size());
  if (o.stride_px < 1 || !(o.min_distance_px >= 0) || !(o.max_distance_px > o.min_distance_px) ||
      !(o.confidence > 0 && o.confidence <= 1))
    invalid_argument("silhouette pairs: stride {} px, distances [{}, {}] px or confidence {} out of range", o.stride_px,
                     o.min_distance_px, o.max_distance_px, o.confidence);
  std::vector<ViewCorrespondences> out;
  for (size_t v = 0; v < renders.size(); ++v) {
    const SourceView& render = renders[v];
    const cv::Mat& target = target_masks[v];
    if (target.type() != CV_8UC1 || target.size() != render.triangle_ids.size() ||
        render.barycentrics.size() != render.triangle_ids.size())
      invalid_argument("silhouette pairs: view {}: target mask and render buffers differ in size or type", v);
    const cv::Mat rendered = render.triangle_ids >= 0;
    ViewCorrespondences view{static_cast<int>(v), {}};
    if (cv::countNonZero(rendered) == 0 || cv::countNonZero(target) == 0) {
      out.push_back(std::move(view));
      continue;
    }
    const NearestPixel nearest_target(target), nearest_render(rendered);
    const auto add = [&](cv::Point surface_px, cv::Vec2f target_px) {
      const int triangle = render.triangle_ids.at<int32_t>(surface_px.y, surface_px.x);
      if (triangle < 0) return;
      const cv::Vec2f b = render.barycentrics.at<cv::Vec2f>(surface_px.y, surface_px.x);
      Correspondence c;
      c.surface = {static_cast<uint32_t>(triangle), b[0], b[1]};
      c.target_px = {target_px[0], target_px[1]};
      c.confidence = o.confidence;
      c.name = "silhouette";
      c.source_px = {surface_px.x + 0.5f, surface_px.y + 0.5f};
      view.pairs.push_back(c);
    };
    for (int y = o.stride_px / 2; y < target.rows; y += o.stride_px) {
      for (int x = o.stride_px / 2; x < target.cols; x += o.stride_px) {
        const bool in_render = rendered.at<uint8_t>(y, x) != 0, in_target = target.at<uint8_t>(y, x) != 0;
        if (in_render == in_target) continue;
        // Outside the target: this surface point belongs at the nearest target pixel. Uncovered
        // target: the nearest surface point of the render belongs here.
        const NearestPixel& nearest = in_render ? nearest_target : nearest_render;
        const float d = nearest.distance.at<float>(y, x);
        if (d < o.min_distance_px || d > o.max_distance_px) continue;
        const cv::Point n = nearest.at(x, y);
        if (n.x < 0) continue;
        if (in_render) add({x, y}, pixel_centre(n));
        else add(n, pixel_centre({x, y}));
      }
    }
    out.push_back(std::move(view));
  }
  return out;
}

}  // namespace a3d::keypoints
