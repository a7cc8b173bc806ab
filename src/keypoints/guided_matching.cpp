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
#include "keypoints/patch_correlator.h"
#include "keypoints/texture.h"

namespace a3d::keypoints {
namespace {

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

PatchCorrelationOptions correlation_options(const GuidedMatchingOptions& o) {
  return {o.patch_radius_px, o.search_radius_px, o.min_ncc, o.min_peak_margin, o.colour};
}

}  // namespace

cv::Mat matched_pixels(const std::vector<Correspondence>& matches, cv::Size size, int radius) {
  cv::Mat matched(size, CV_8UC1, cv::Scalar(0));
  for (const Correspondence& c : matches)
    cv::circle(matched, cv::Point(static_cast<int>(c.source_px.x()), static_cast<int>(c.source_px.y())), radius,
               cv::Scalar(255), cv::FILLED);
  return matched;
}

Eigen::Vector3f neighbourhood_of(const Correspondence& c, const SourceGeometry& geometry) {
  return geometry.empty() ? Eigen::Vector3f(c.source_px.x(), c.source_px.y(), 0.0f)
                          : surface_position(geometry, c.surface);
}

std::vector<MatchForVerification> for_verification(const std::vector<Correspondence>& pairs,
                                                   const SourceGeometry& geometry) {
  std::vector<MatchForVerification> out;
  out.reserve(pairs.size());
  for (const Correspondence& c : pairs) out.push_back({c.source_px, c.target_px, neighbourhood_of(c, geometry)});
  return out;
}

std::vector<Correspondence> locally_verified(std::vector<Correspondence> pairs, const SourceGeometry& geometry,
                                             int view_size, const LocalConsistencyOptions& local) {
  const auto keep = locally_consistent(for_verification(pairs, geometry), view_size, local);
  std::vector<Correspondence> out;
  for (size_t i = 0; i < pairs.size(); ++i)
    if (keep[i]) out.push_back(std::move(pairs[i]));
  return out;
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

  const TextureMeasure texture = TextureMeasure::of_colour(source.colour, r);
  PatchCorrelator correlator(source, target_image, correlation_options(o));
  Rejections why;
  // A candidate's whole patch must be on the surface.
  const cv::Mat on_surface = patches_on_surface(ids, r);
  // Pixels already matched are not candidates again.
  const cv::Mat matched = matched_pixels(verified, ids.size(), std::max(1, step / 2));

  const std::vector<MatchForVerification> basis = for_verification(verified, geometry);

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
      const auto linear = affine ? plausible_linear(affine->leftCols<2>()) : std::nullopt;
      if (!linear) {  // no model, or a mirrored or collapsed map: no local motion
        ++why.no_model;
        continue;
      }
      const Eigen::Vector2f s = lifted->source_px, predicted = apply(*affine, s);
      if (!correlator.fits(predicted) ||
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
