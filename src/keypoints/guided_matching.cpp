#include "keypoints/guided_matching.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "keypoints/masks.h"
#include "keypoints/texture.h"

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

// The correlation step of guided matching: the source patch around a pixel, resampled into the
// target's frame by a local linear map, searched for by normalised cross-correlation in a small
// window around a target position.
class PatchCorrelator {
 public:
  PatchCorrelator(const SourceView& source, const cv::Mat& target_image, const GuidedMatchingOptions& o)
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
  int margin() const { return r_ + w_ + 2; }

  // The sub-pixel correlation peak near `around` for source pixel `s` under `linear`, with its
  // score; nothing when the peak is weak, ambiguous or on the window's rim.
  std::optional<std::pair<Eigen::Vector2f, float>> locate(const Eigen::Vector2f& s, const Eigen::Matrix2f& linear,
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

 private:
  const GuidedMatchingOptions& o_;
  int r_ = 1, w_ = 1;
  cv::Mat source_, target_, templ_, region_, scores_;
};

// The linear part of a local affine when it is a plausible local motion: not mirrored, not
// collapsed, not exploded.
std::optional<Eigen::Matrix2f> plausible_linear(const std::optional<LocalAffine>& affine) {
  if (!affine) return std::nullopt;
  const Eigen::Matrix2f linear = affine->leftCols<2>();
  const float det = linear.determinant();
  if (!(det > 0.1f && det < 10.0f)) return std::nullopt;
  return linear;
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
  check_view_pair("guided matching", source, target_image, target_mask);
  std::vector<Correspondence> out;
  if (o.rounds == 0 || static_cast<int>(verified.size()) < local.min_support) return out;
  const cv::Mat& ids = source.triangle_ids;
  const int width = ids.cols, height = ids.rows, view_size = std::max(width, height);
  const float scale = static_cast<float>(view_size) / 256.0f;
  const int r = std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale)));
  const int step = std::max(1, static_cast<int>(std::lround(o.grid_step_px * scale)));
  const float reach = o.max_reach_px * scale;

  cv::Mat source_grey;
  to_gray(source.colour).convertTo(source_grey, CV_32F);
  const TextureMeasure texture(source_grey, r);
  PatchCorrelator correlator(source, target_image, o);
  Rejections why;
  // A candidate's whole patch must be on the surface.
  const cv::Mat on_surface = patches_on_surface(ids, r);
  // Pixels already matched are not candidates again.
  cv::Mat matched(height, width, CV_8UC1, cv::Scalar(0));
  for (const Correspondence& c : verified)
    cv::circle(matched, cv::Point(static_cast<int>(c.source_px.x()), static_cast<int>(c.source_px.y())),
               std::max(1, step / 2), cv::Scalar(255), cv::FILLED);

  std::vector<MatchForVerification> basis;
  basis.reserve(verified.size());
  for (const Correspondence& c : verified) basis.push_back({c.source_px, c.target_px, neighbourhood_of(c, geometry)});

  const int margin = correlator.margin();
  for (int y = step / 2; y < height; y += step) {
    for (int x = step / 2; x < width; x += step) {
      if (!on_surface.at<uint8_t>(y, x) || matched.at<uint8_t>(y, x)) continue;
      ++why.candidates;
      if (!texture.textured(x, y, o.min_patch_contrast, o.min_corner_gradient)) {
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
      const auto linear = plausible_linear(affine);
      if (!linear) {  // no model, or a mirrored or collapsed map: no local motion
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

      const auto peak = correlator.locate(s, *linear, predicted);
      if (!peak) {
        ++why.weak;
        continue;
      }
      const Eigen::Vector2f found = peak->first;
      const int tx = static_cast<int>(found.x()), ty = static_cast<int>(found.y());
      if (tx < 0 || ty < 0 || tx >= width || ty >= height || !target_mask.at<uint8_t>(ty, tx)) {
        ++why.outside;
        continue;
      }
      ++why.kept;
      out.push_back(make_correspondence(*lifted, found, std::clamp(peak->second, 0.0f, 1.0f)));
    }
  }
  spdlog::debug("keypoints: guided matching from {} matches: {} candidates, {} flat, {} not lifted, {} far, {} "
                "without a local model, {} outside the target, {} weak or ambiguous, {} kept",
                basis.size(), why.candidates, why.flat, why.unlifted, why.far, why.no_model, why.outside, why.weak,
                why.kept);
  return out;
}

}  // namespace a3d::keypoints
