#include "keypoints/pose_guided.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "keypoints/guided_matching.h"
#include "keypoints/masks.h"
#include "keypoints/patch_correlator.h"
#include "keypoints/texture.h"

namespace a3d::keypoints {
namespace {

void check(const SourceView& source, const DensePrediction& p, const PoseGuidedOptions& o) {
  const cv::Size size = source.triangle_ids.size();
  if (p.target_px.type() != CV_32FC2 || p.target_px.size() != size)
    invalid_argument("pose-guided re-matching: the prediction must be CV_32FC2 of the render's size {}×{}", size.width,
                     size.height);
  if (p.visible.type() != CV_8UC1 || p.visible.size() != size)
    invalid_argument("pose-guided re-matching: the prediction's visibility mask must be CV_8UC1 of the render's size");
  if (!(o.radius_px > 0.0f) || !std::isfinite(o.radius_px))
    invalid_argument("pose-guided re-matching: radius {} px must be positive", o.radius_px);
  if (!(o.grid_step_px > 0.0f))
    invalid_argument("pose-guided re-matching: grid step {} must be positive", o.grid_step_px);
  if (o.patch_radius_px < 1)
    invalid_argument("pose-guided re-matching: patch radius {} must be at least 1", o.patch_radius_px);
  if (!(o.min_ncc > 0.0f && o.min_ncc <= 1.0f))
    invalid_argument("pose-guided re-matching: min NCC {} outside (0, 1]", o.min_ncc);
}

std::optional<Eigen::Vector2f> predicted_at(const DensePrediction& p, int x, int y) {
  if (x < 0 || y < 0 || x >= p.target_px.cols || y >= p.target_px.rows) return std::nullopt;
  const cv::Vec2f v = p.target_px.at<cv::Vec2f>(y, x);
  if (!std::isfinite(v[0]) || !std::isfinite(v[1])) return std::nullopt;
  return Eigen::Vector2f(v[0], v[1]);
}

// Where new matches may be searched for: predicted and visible.
std::optional<Eigen::Vector2f> visible_at(const DensePrediction& p, int x, int y) {
  if (x < 0 || y < 0 || x >= p.visible.cols || y >= p.visible.rows || !p.visible.at<uint8_t>(y, x)) return std::nullopt;
  return predicted_at(p, x, y);
}

// The prediction's local linear map at a pixel, by central differences over ±d pixels; nothing
// when a neighbour has no prediction (silhouette or occlusion edges, where the map is not smooth).
std::optional<Eigen::Matrix2f> predicted_linear(const DensePrediction& p, int x, int y, int d) {
  const auto left = visible_at(p, x - d, y), right = visible_at(p, x + d, y);
  const auto up = visible_at(p, x, y - d), down = visible_at(p, x, y + d);
  if (!left || !right || !up || !down) return std::nullopt;
  Eigen::Matrix2f linear;
  linear.col(0) = (*right - *left) / (2.0f * d);
  linear.col(1) = (*down - *up) / (2.0f * d);
  return plausible_linear(linear);
}

// Whether the other views' matches near `where` agree with the pose (PoseEvidence).
class Trust {
 public:
  // Without geometry, neighbourhoods are source pixels (neighbourhood_of) and the reach is one.
  Trust(const std::vector<PoseEvidence>* evidence, const SourceView& source, bool in_pixels,
        const PoseGuidedOptions& o, float scale)
      : evidence_(evidence), camera_(source.camera), in_pixels_(in_pixels), o_(o),
        reach_px_(o.evidence_reach_px * scale) {}
  bool at(const Eigen::Vector3f& where) {
    if (!evidence_) return true;
    const float reach =
        in_pixels_ ? reach_px_ : reach_px_ * std::max(camera_.depth(where), 0.0f) / camera_.focal_px();
    residuals_.clear();
    for (const PoseEvidence& e : *evidence_)
      if ((e.where - where).squaredNorm() <= reach * reach) residuals_.push_back(e.residual_px);
    if (static_cast<int>(residuals_.size()) < std::max(1, o_.min_evidence)) return false;
    std::nth_element(residuals_.begin(), residuals_.begin() + residuals_.size() / 2, residuals_.end());
    return residuals_[residuals_.size() / 2] <= o_.radius_px;
  }

 private:
  const std::vector<PoseEvidence>* evidence_;
  const render::Camera& camera_;
  bool in_pixels_;
  const PoseGuidedOptions& o_;
  float reach_px_;
  std::vector<float> residuals_;
};

}  // namespace

std::vector<Correspondence> rematch_with_prediction(const SourceView& source, const cv::Mat& target_image,
                                                    const cv::Mat& target_mask, const SourceGeometry& geometry,
                                                    const std::vector<Correspondence>& matches,
                                                    const DensePrediction& prediction,
                                                    const std::vector<PoseEvidence>* evidence,
                                                    const PoseGuidedOptions& o,
                                                    const LocalConsistencyOptions& local, const LiftOptions& lift,
                                                    RematchCounts* counts_out) {
  check_view_pair("pose-guided re-matching", source, target_image, target_mask);
  check(source, prediction, o);
  RematchCounts counts;
  const cv::Mat& ids = source.triangle_ids;
  const int width = ids.cols, height = ids.rows, view_size = std::max(width, height);
  const float scale = static_cast<float>(view_size) / 256.0f;
  const int step = std::max(1, static_cast<int>(std::lround(o.grid_step_px * scale)));
  const int r = std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale)));

  Trust trust(evidence, source, geometry.empty(), o, scale);
  std::vector<Correspondence> out;
  for (const Correspondence& c : matches) {
    const auto p = predicted_at(prediction, static_cast<int>(c.source_px.x()), static_cast<int>(c.source_px.y()));
    if (o.reject && p && (*p - c.target_px).norm() > o.radius_px) {
      if (trust.at(neighbourhood_of(c, geometry))) {
        ++counts.rejected;
        continue;
      }
      ++counts.untrusted;
    }
    ++counts.kept;
    out.push_back(c);
  }
  const cv::Mat matched = matched_pixels(out, ids.size(), std::max(1, step / 2));

  // The window must reach the radius, and one pixel beyond it: a peak on the rim is refused.
  PatchCorrelationOptions correlation{o.patch_radius_px, static_cast<int>(std::ceil(o.radius_px / scale)) + 1,
                                      o.min_ncc, o.min_peak_margin, o.colour};
  PatchCorrelator correlator(source, target_image, correlation);
  const TextureMeasure texture = TextureMeasure::of_colour(source.colour, r);
  const cv::Mat on_surface = patches_on_surface(ids, r);
  const int d = std::max(1, step);
  for (int y = step / 2; o.add && y < height; y += step) {
    for (int x = step / 2; x < width; x += step) {
      if (!on_surface.at<uint8_t>(y, x) || matched.at<uint8_t>(y, x)) continue;
      if (!texture.textured(x, y, o.min_patch_contrast, o.min_corner_gradient)) continue;
      const auto predicted = visible_at(prediction, x, y);
      if (!predicted) continue;
      if (!correlator.fits(*predicted)) continue;
      const auto linear = predicted_linear(prediction, x, y, d);
      if (!linear) continue;
      const auto lifted = lift_to_surface(source, geometry, Eigen::Vector2f(x + 0.5f, y + 0.5f), lift);
      if (!lifted) continue;
      Correspondence probe;
      probe.surface = lifted->surface;
      probe.source_px = lifted->source_px;
      if (!trust.at(neighbourhood_of(probe, geometry))) continue;
      // The prediction is of the pixel centre; the lifted anchor may sit a fraction of a pixel away.
      const Eigen::Vector2f centre = *predicted + *linear * (lifted->source_px - Eigen::Vector2f(x + 0.5f, y + 0.5f));
      const auto peak = correlator.locate(lifted->source_px, *linear, centre);
      if (!peak || (peak->first - centre).norm() > o.radius_px) continue;
      const int tx = static_cast<int>(peak->first.x()), ty = static_cast<int>(peak->first.y());
      if (tx < 0 || ty < 0 || tx >= width || ty >= height || !target_mask.at<uint8_t>(ty, tx)) continue;
      ++counts.added;
      out.push_back(make_correspondence(*lifted, peak->first, std::clamp(peak->second, 0.0f, 1.0f)));
    }
  }

  if (o.verify_locally && !out.empty()) out = locally_verified(std::move(out), geometry, view_size, local);
  counts.after_verification = static_cast<int>(out.size());
  spdlog::debug("keypoints: pose-guided re-matching within {:.2f} px: {} matches kept, {} rejected, {} kept as the "
                "pose is not trusted there, {} added, {} after verification",
                o.radius_px, counts.kept, counts.rejected, counts.untrusted, counts.added, counts.after_verification);
  if (counts_out) *counts_out = counts;
  return out;
}

}  // namespace a3d::keypoints
