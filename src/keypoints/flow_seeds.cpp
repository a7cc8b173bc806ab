#include "keypoints/flow_seeds.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "keypoints/masks.h"
#include "keypoints/texture.h"

namespace a3d::keypoints {
namespace {

void check(const FlowSeedOptions& o) {
  if (!(o.grid_step_px > 0.0f)) invalid_argument("flow seeds: grid step {} must be positive", o.grid_step_px);
  if (!(o.max_round_trip_px > 0.0f))
    invalid_argument("flow seeds: round-trip tolerance {} must be positive", o.max_round_trip_px);
  if (o.patch_radius_px < 1) invalid_argument("flow seeds: patch radius {} must be at least 1", o.patch_radius_px);
  if (!(o.upscale >= 1.0f && o.upscale <= 4.0f)) invalid_argument("flow seeds: upscale {} outside [1, 4]", o.upscale);
}

// Grey image with the background set to black: the flow sees the silhouette as an edge of the
// same strength in both images, and nothing of whatever lies behind.
cv::Mat masked_grey(const cv::Mat& image, const cv::Mat& mask, float upscale) {
  cv::Mat grey = to_gray(image), out(grey.size(), CV_8UC1, cv::Scalar(0));
  grey.copyTo(out, mask);
  if (upscale != 1.0f) cv::resize(out, out, cv::Size(), upscale, upscale, cv::INTER_LINEAR);
  return out;
}

// Bilinear sample of a CV_32FC2 field at a point in pixel-centre coordinates (camera.h
// convention), clamped to the field's border.
cv::Vec2f sample(const cv::Mat& field, float x, float y) {
  const float fx = std::clamp(x - 0.5f, 0.0f, float(field.cols - 1)), fy = std::clamp(y - 0.5f, 0.0f, float(field.rows - 1));
  const int x0 = std::min(static_cast<int>(fx), field.cols - 2), y0 = std::min(static_cast<int>(fy), field.rows - 2);
  const float ax = fx - x0, ay = fy - y0;
  const auto at = [&](int dx, int dy) { return field.at<cv::Vec2f>(y0 + dy, x0 + dx); };
  return (1 - ay) * ((1 - ax) * at(0, 0) + ax * at(1, 0)) + ay * ((1 - ax) * at(0, 1) + ax * at(1, 1));
}

}  // namespace

std::vector<Correspondence> flow_seeds(const SourceView& source, const cv::Mat& target_image,
                                       const cv::Mat& target_mask, const SourceGeometry& geometry,
                                       const FlowSeedOptions& o, const LiftOptions& lift) {
  check(o);
  check_view_pair("flow seeds", source, target_image, target_mask);
  const cv::Mat& ids = source.triangle_ids;
  const int width = ids.cols, height = ids.rows;
  const float scale = static_cast<float>(std::max(width, height)) / 256.0f;
  const int r = std::max(1, static_cast<int>(std::lround(o.patch_radius_px * scale)));
  const int step = std::max(1, static_cast<int>(std::lround(o.grid_step_px * scale)));
  const float round_trip = o.max_round_trip_px * scale;

  const cv::Mat source_mask = ids >= 0;
  const cv::Mat s = masked_grey(source.colour, source_mask, o.upscale);
  const cv::Mat t = masked_grey(target_image, target_mask, o.upscale);
  cv::Mat forward, backward;
  const auto dis = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_MEDIUM);
  dis->calc(s, t, forward);
  dis->calc(t, s, backward);

  // The texture floors are off by default; their image measures are made only when one is set.
  std::optional<TextureMeasure> texture;
  if (o.min_patch_contrast > 0.0f || o.min_corner_gradient > 0.0f)
    texture.emplace(TextureMeasure::of_colour(source.colour, r));
  // A seed's whole patch must be on the surface, like a guided-matching candidate: near the
  // silhouette the flow follows the outline, not the surface.
  const cv::Mat on_surface = patches_on_surface(ids, r);

  std::vector<Correspondence> out;
  int candidates = 0, flat = 0, inconsistent = 0, outside = 0, unlifted = 0;
  for (int y = step / 2; y < height; y += step) {
    for (int x = step / 2; x < width; x += step) {
      if (!on_surface.at<uint8_t>(y, x)) continue;
      ++candidates;
      if (texture && !texture->textured(x, y, o.min_patch_contrast, o.min_corner_gradient)) {
        ++flat;
        continue;
      }
      // Flow fields live on the enlarged grid; positions are converted through pixel centres.
      const float ux = (x + 0.5f) * o.upscale, uy = (y + 0.5f) * o.upscale;
      const cv::Vec2f f = sample(forward, ux, uy);
      const float tx = ux + f[0], ty = uy + f[1];
      const cv::Vec2f b = sample(backward, tx, ty);
      const float error = std::hypot(f[0] + b[0], f[1] + b[1]) / o.upscale;
      if (error > round_trip) {
        ++inconsistent;
        continue;
      }
      const Eigen::Vector2f target_px(tx / o.upscale, ty / o.upscale);
      const int px = static_cast<int>(std::floor(target_px.x())), py = static_cast<int>(std::floor(target_px.y()));
      if (px < 0 || py < 0 || px >= width || py >= height || !target_mask.at<uint8_t>(py, px)) {
        ++outside;
        continue;
      }
      const auto lifted = lift_to_surface(source, geometry, Eigen::Vector2f(x + 0.5f, y + 0.5f), lift);
      if (!lifted) {
        ++unlifted;
        continue;
      }
      out.push_back(make_correspondence(*lifted, target_px, std::clamp(1.0f - error / round_trip, 0.0f, 1.0f)));
    }
  }
  spdlog::debug("keypoints: flow seeds: {} candidates, {} flat, {} failed the round trip, {} outside the target, "
                "{} not lifted, {} kept",
                candidates, flat, inconsistent, outside, unlifted, out.size());
  return out;
}

}  // namespace a3d::keypoints
