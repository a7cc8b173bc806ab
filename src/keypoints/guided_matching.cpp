#include "keypoints/guided_matching.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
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

// The grey-level standard deviation of a (2r+1)² box from integral images.
float box_stddev(const cv::Mat& sum, const cv::Mat& sqsum, int x, int y, int r) {
  const int x0 = x - r, y0 = y - r, x1 = x + r + 1, y1 = y + r + 1;
  const auto box = [&](const cv::Mat& m) {
    return m.at<double>(y1, x1) - m.at<double>(y0, x1) - m.at<double>(y1, x0) + m.at<double>(y0, x0);
  };
  const double n = double((2 * r + 1) * (2 * r + 1));
  const double mean = box(sum) / n;
  return static_cast<float>(std::sqrt(std::max(0.0, box(sqsum) / n - mean * mean)));
}

// Why candidates were not kept, for the debug log.
struct Rejections {
  int candidates = 0, flat = 0, unlifted = 0, far = 0, no_model = 0, outside = 0, weak = 0, kept = 0;
};

void check(const GuidedMatchingOptions& o) {
  if (o.rounds < 0) invalid_argument("guided matching: rounds {} must not be negative", o.rounds);
  if (!(o.grid_step_px > 0.0f)) invalid_argument("guided matching: grid step {} must be positive", o.grid_step_px);
  if (o.patch_radius_px < 1 || o.search_radius_px < 1)
    invalid_argument("guided matching: patch radius {} and search radius {} must be at least 1", o.patch_radius_px,
                     o.search_radius_px);
  if (!(o.min_ncc > 0.0f && o.min_ncc <= 1.0f)) invalid_argument("guided matching: min NCC {} outside (0, 1]", o.min_ncc);
  if (!(o.max_reach_px > 0.0f)) invalid_argument("guided matching: reach {} must be positive", o.max_reach_px);
}

}  // namespace

Eigen::Vector3f neighbourhood_of(const Correspondence& c, const SourceGeometry& geometry) {
  return geometry.empty() ? Eigen::Vector3f(c.source_px.x(), c.source_px.y(), 0.0f)
                          : surface_position(geometry, c.surface);
}

std::vector<Correspondence> guided_matches(const SourceView& source, const cv::Mat& target_image,
                                           const cv::Mat& target_mask, const SourceGeometry& geometry,
                                           const std::vector<Correspondence>& verified,
                                           const GuidedMatchingOptions& o, const LocalConsistencyOptions& local,
                                           const LiftOptions& lift) {
  check(o);
  if (source.triangle_ids.type() != CV_32SC1 || source.colour.size() != source.triangle_ids.size())
    invalid_argument("guided matching: the source needs a CV_32SC1 triangle-id buffer of its render's size");
  if (target_image.size() != source.colour.size() || target_mask.size() != source.colour.size() ||
      target_mask.type() != CV_8UC1)
    invalid_argument("guided matching: target image {}x{} and CV_8UC1 mask {}x{} must match the {}x{} render",
                     target_image.cols, target_image.rows, target_mask.cols, target_mask.rows, source.colour.cols,
                     source.colour.rows);
  std::vector<Correspondence> out;
  if (o.rounds == 0 || static_cast<int>(verified.size()) < local.min_support) return out;
  const cv::Mat& ids = source.triangle_ids;
  const int width = ids.cols, height = ids.rows, view_size = std::max(width, height);
  const float scale = static_cast<float>(view_size) / 256.0f;
  const int r = std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale)));
  const int w = std::max(1, static_cast<int>(std::lround(o.search_radius_px * scale)));
  const int step = std::max(1, static_cast<int>(std::lround(o.grid_step_px * scale)));
  const float reach = o.max_reach_px * scale;

  cv::Mat source_grey, target_grey, source_match, target_match;
  to_gray(source.colour).convertTo(source_grey, CV_32F);
  // Colour triples what a patch says: on smooth textures a grey patch correlates with chance
  // offsets far more often.
  if (o.colour) {
    to_rgb(source.colour).convertTo(source_match, CV_32FC3);
    to_rgb(target_image).convertTo(target_match, CV_32FC3);
  } else {
    source_match = source_grey;
    to_gray(target_image).convertTo(target_match, CV_32F);
  }
  cv::Mat sum, sqsum;
  cv::integral(source_grey, sum, sqsum, CV_64F, CV_64F);
  // Structure tensor per pixel, boxed over the patch: its smaller eigenvalue says whether the
  // patch pins a position in both directions (a corner or blob) or only across an edge, where a
  // match can slide along the edge.
  cv::Mat gx, gy;
  cv::Sobel(source_grey, gx, CV_32F, 1, 0, 3, 1.0 / 8.0);
  cv::Sobel(source_grey, gy, CV_32F, 0, 1, 3, 1.0 / 8.0);
  cv::Mat gxx, gyy, gxy;
  const cv::Size box_size(2 * std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale))) + 1,
                          2 * std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale))) + 1);
  cv::boxFilter(gx.mul(gx), gxx, CV_32F, box_size);
  cv::boxFilter(gy.mul(gy), gyy, CV_32F, box_size);
  cv::boxFilter(gx.mul(gy), gxy, CV_32F, box_size);
  const auto min_gradient = [&](int x, int y) {
    const float a = gxx.at<float>(y, x), b = gxy.at<float>(y, x), c = gyy.at<float>(y, x);
    const float half_trace = 0.5f * (a + c), root = std::sqrt(0.25f * (a - c) * (a - c) + b * b);
    return std::sqrt(std::max(0.0f, half_trace - root));
  };
  Rejections why;
  // A candidate's whole patch must be on the surface: a patch that mixes in background would be
  // compared against whatever lies behind the target.
  cv::Mat background = (ids < 0), on_surface;
  cv::dilate(background, on_surface, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * r + 1, 2 * r + 1)));
  on_surface = on_surface == 0;
  // Pixels already matched are not candidates again.
  cv::Mat matched(height, width, CV_8UC1, cv::Scalar(0));
  for (const Correspondence& c : verified)
    cv::circle(matched, cv::Point(static_cast<int>(c.source_px.x()), static_cast<int>(c.source_px.y())),
               std::max(1, step / 2), cv::Scalar(255), cv::FILLED);

  std::vector<MatchForVerification> basis;
  basis.reserve(verified.size());
  for (const Correspondence& c : verified) basis.push_back({c.source_px, c.target_px, neighbourhood_of(c, geometry)});

  const int margin = r + w + 2;
  const cv::Size patch(2 * r + 1, 2 * r + 1), window(2 * (r + w) + 1, 2 * (r + w) + 1);
  cv::Mat templ, region, scores;
  for (int y = step / 2; y < height; y += step) {
    for (int x = step / 2; x < width; x += step) {
      if (!on_surface.at<uint8_t>(y, x) || matched.at<uint8_t>(y, x)) continue;
      ++why.candidates;
      if (box_stddev(sum, sqsum, x, y, r) < o.min_patch_contrast || min_gradient(x, y) < o.min_corner_gradient) {
        ++why.flat;
        continue;
      }
      const Eigen::Vector2f centre(x + 0.5f, y + 0.5f);
      const auto lifted = lift_to_surface(source, geometry, centre, lift);
      if (!lifted) {
        ++why.unlifted;
        continue;
      }
      Correspondence probe;
      probe.surface = lifted->surface;
      probe.source_px = lifted->source_px;
      const Eigen::Vector3f where = neighbourhood_of(probe, geometry);
      // Guidance only close to verified matches: far away, a part may move by another map.
      float nearest = std::numeric_limits<float>::infinity();
      int nearest_index = -1;
      for (size_t i = 0; i < basis.size(); ++i)
        if (const float d = (basis[i].neighbourhood - where).squaredNorm(); d < nearest) {
          nearest = d;
          nearest_index = static_cast<int>(i);
        }
      if ((basis[nearest_index].source_px - lifted->source_px).norm() > reach) {
        ++why.far;
        continue;
      }
      const auto affine = fit_local_affine(basis, where, view_size, local);
      const Eigen::Matrix2f linear = affine ? Eigen::Matrix2f(affine->leftCols<2>()) : Eigen::Matrix2f::Zero();
      const float det = linear.determinant();
      if (!(det > 0.1f && det < 10.0f)) {  // no model, or a mirrored or collapsed map: no local motion
        ++why.no_model;
        continue;
      }
      const Eigen::Vector2f s = lifted->source_px, predicted = apply(*affine, s);
      if (predicted.x() < margin || predicted.y() < margin || predicted.x() > width - margin ||
          predicted.y() > height - margin ||
          !target_mask.at<uint8_t>(static_cast<int>(predicted.y()), static_cast<int>(predicted.x()))) {
        ++why.outside;
        continue;
      }

      // The source patch resampled into the target's frame: template pixel (u, v) is the target
      // offset (u − r, v − r) from the predicted position, i.e. source s + L⁻¹·offset.
      const Eigen::Matrix2f inverse = linear.inverse();
      const Eigen::Vector2f offset = s - Eigen::Vector2f(0.5f, 0.5f) - inverse * Eigen::Vector2f(float(r), float(r));
      const cv::Matx23d to_source(inverse(0, 0), inverse(0, 1), offset.x(), inverse(1, 0), inverse(1, 1), offset.y());
      cv::warpAffine(source_match, templ, to_source, patch, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                     cv::BORDER_REPLICATE);
      cv::getRectSubPix(target_match, window, cv::Point2f(predicted.x() - 0.5f, predicted.y() - 0.5f), region, CV_32F);
      cv::matchTemplate(region, templ, scores, cv::TM_CCOEFF_NORMED);
      const Peak peak = find_peak(scores);
      // A peak on the window's rim may be the slope of a better one outside it.
      if (peak.x == 0 || peak.y == 0 || peak.x == scores.cols - 1 || peak.y == scores.rows - 1 ||
          peak.score < o.min_ncc || peak.score - peak.second < o.min_peak_margin) {
        ++why.weak;
        continue;
      }
      const auto at = [&](int dx, int dy) { return scores.at<float>(peak.y + dy, peak.x + dx); };
      const Eigen::Vector2f found =
          predicted + Eigen::Vector2f(float(peak.x - w) + parabola_vertex(at(-1, 0), at(0, 0), at(1, 0)),
                                      float(peak.y - w) + parabola_vertex(at(0, -1), at(0, 0), at(0, 1)));
      const int tx = static_cast<int>(found.x()), ty = static_cast<int>(found.y());
      if (tx < 0 || ty < 0 || tx >= width || ty >= height || !target_mask.at<uint8_t>(ty, tx)) {
        ++why.outside;
        continue;
      }
      ++why.kept;
      out.push_back(make_correspondence(*lifted, found, std::clamp(peak.score, 0.0f, 1.0f)));
    }
  }
  spdlog::debug("keypoints: guided matching from {} matches: {} candidates, {} flat, {} not lifted, {} far, {} "
                "without a local model, {} outside the target, {} weak or ambiguous, {} kept",
                verified.size(), why.candidates, why.flat, why.unlifted, why.far, why.no_model, why.outside, why.weak,
                why.kept);
  return out;
}

}  // namespace a3d::keypoints
