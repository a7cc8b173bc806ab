#include "keypoints/patch_correlator.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "keypoints/masks.h"

namespace a3d::keypoints {
namespace {

struct Peak {
  int x = 0, y = 0;
  float score = -1;
  float second = -1;  // the best other local maximum of the window
};

Peak find_peak(const cv::Mat& scores) {
  Peak p;
  for (int y = 0; y < scores.rows; ++y)
    for (int x = 0; x < scores.cols; ++x)
      if (const float s = scores.at<float>(y, x); s > p.score) p = {x, y, s, -1};
  for (int y = 0; y < scores.rows; ++y) {
    for (int x = 0; x < scores.cols; ++x) {
      if (x == p.x && y == p.y) continue;
      const float s = scores.at<float>(y, x);
      bool local_max = true;
      for (int dy = -1; dy <= 1 && local_max; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if ((dx || dy) && xx >= 0 && yy >= 0 && xx < scores.cols && yy < scores.rows &&
              scores.at<float>(yy, xx) > s) {
            local_max = false;
            break;
          }
        }
      if (local_max) p.second = std::max(p.second, s);
    }
  }
  return p;
}

// Offset of a parabola's vertex through three samples at −1, 0, +1.
float parabola_vertex(float left, float centre, float right) {
  const float curvature = left - 2.0f * centre + right;
  if (curvature >= 0.0f) return 0.0f;
  return std::clamp(0.5f * (left - right) / curvature, -0.5f, 0.5f);
}

}  // namespace

PatchCorrelator::PatchCorrelator(const SourceView& source, const cv::Mat& target_image,
                                 const PatchCorrelationOptions& o)
    : o_(o) {
  const int width = source.colour.cols, height = source.colour.rows;
  const float scale = static_cast<float>(std::max(width, height)) / 256.0f;
  r_ = std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale)));
  w_ = std::max(1, static_cast<int>(std::lround(o.search_radius_px * scale)));
  // Colour triples what a patch says: on smooth textures a grey patch correlates with chance
  // offsets far more often.
  if (o.colour) {
    to_rgb(source.colour).convertTo(source_, CV_32FC3);
    to_rgb(target_image).convertTo(target_, CV_32FC3);
  } else {
    to_gray(source.colour).convertTo(source_, CV_32F);
    to_gray(target_image).convertTo(target_, CV_32F);
  }
}

std::optional<std::pair<Eigen::Vector2f, float>> PatchCorrelator::locate(const Eigen::Vector2f& s,
                                                                         const Eigen::Matrix2f& linear,
                                                                         const Eigen::Vector2f& around) {
  // Template pixel (u, v) is the target offset (u − r, v − r) from `around`, i.e. source
  // s + L⁻¹·offset.
  const Eigen::Matrix2f inverse = linear.inverse();
  const Eigen::Vector2f offset = s - Eigen::Vector2f(0.5f, 0.5f) - inverse * Eigen::Vector2f(float(r_), float(r_));
  const cv::Matx23d to_source(inverse(0, 0), inverse(0, 1), offset.x(), inverse(1, 0), inverse(1, 1), offset.y());
  cv::warpAffine(source_, templ_, to_source, cv::Size(2 * r_ + 1, 2 * r_ + 1), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                 cv::BORDER_REPLICATE);
  const cv::Size window(2 * (r_ + w_) + 1, 2 * (r_ + w_) + 1);
  cv::getRectSubPix(target_, window, cv::Point2f(around.x() - 0.5f, around.y() - 0.5f), region_, CV_32F);
  cv::matchTemplate(region_, templ_, scores_, cv::TM_CCOEFF_NORMED);
  const Peak peak = find_peak(scores_);
  // A peak on the window's rim may be the slope of a better one outside it.
  if (peak.x == 0 || peak.y == 0 || peak.x == scores_.cols - 1 || peak.y == scores_.rows - 1 ||
      peak.score < o_.min_ncc || peak.score - peak.second < o_.min_peak_margin)
    return std::nullopt;
  const auto at = [&](int dx, int dy) { return scores_.at<float>(peak.y + dy, peak.x + dx); };
  const Eigen::Vector2f found =
      around + Eigen::Vector2f(float(peak.x - w_) + parabola_vertex(at(-1, 0), at(0, 0), at(1, 0)),
                               float(peak.y - w_) + parabola_vertex(at(0, -1), at(0, 0), at(0, 1)));
  return std::make_pair(found, peak.score);
}

std::optional<Eigen::Matrix2f> plausible_linear(const Eigen::Matrix2f& linear) {
  const float det = linear.determinant();
  if (!(det > 0.1f && det < 10.0f)) return std::nullopt;
  return linear;
}

}  // namespace a3d::keypoints
