#include "keypoints/classical.h"

#include <algorithm>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "keypoints/masks.h"

namespace a3d::keypoints {
namespace {

struct Features {
  std::vector<cv::KeyPoint> points;
  cv::Mat descriptors;
};

cv::Ptr<cv::Feature2D> make_detector(const ClassicalOptions& o) {
  if (o.detector == ClassicalOptions::Detector::kAkaze)
    return cv::AKAZE::create(cv::AKAZE::DESCRIPTOR_MLDB, 0, 3, o.akaze_threshold);
  return cv::SIFT::create(std::max(0, o.max_features));
}

Features detect(const cv::Mat& image, const cv::Mat& mask, const ClassicalOptions& o) {
  cv::Mat gray = to_gray(image), m = mask;
  if (o.upscale != 1.0f) {
    cv::resize(gray, gray, cv::Size(), o.upscale, o.upscale, cv::INTER_LINEAR);
    cv::resize(mask, m, gray.size(), 0, 0, cv::INTER_NEAREST);
  }
  Features f;
  make_detector(o)->detectAndCompute(gray, m, f.points, f.descriptors);
  if (o.max_features > 0 && static_cast<int>(f.points.size()) > o.max_features) {
    // AKAZE has no count limit of its own; keep the strongest responses.
    std::vector<int> order(f.points.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
    std::partial_sort(order.begin(), order.begin() + o.max_features, order.end(),
                      [&](int a, int b) { return f.points[a].response > f.points[b].response; });
    Features kept;
    for (int i = 0; i < o.max_features; ++i) {
      kept.points.push_back(f.points[order[i]]);
      kept.descriptors.push_back(f.descriptors.row(order[i]));
    }
    return kept;
  }
  return f;
}

// Per query row: index of the best train row, or −1 when the ratio test fails; and the ratio.
std::vector<std::pair<int, float>> ratio_matches(const cv::DescriptorMatcher& matcher, const cv::Mat& query,
                                                 const cv::Mat& train, float ratio) {
  std::vector<std::vector<cv::DMatch>> knn;
  matcher.knnMatch(query, train, knn, 2);
  std::vector<std::pair<int, float>> best(query.rows, {-1, 1.0f});
  for (const auto& m : knn) {
    if (m.empty()) continue;
    const float r = m.size() < 2 ? 0.0f : m[0].distance / std::max(m[1].distance, 1e-6f);
    if (m.size() < 2 || r < ratio) best[m[0].queryIdx] = {m[0].trainIdx, r};
  }
  return best;
}

// OpenCV keypoints use the index convention on the enlarged image; camera.h uses corners.
Eigen::Vector2f to_pixels(const cv::Point2f& p, float upscale) {
  return {(p.x + 0.5f) / upscale, (p.y + 0.5f) / upscale};
}

}  // namespace

std::vector<ImageMatch> match_images(const cv::Mat& source, const cv::Mat& source_mask, const cv::Mat& target,
                                     const cv::Mat& target_mask, const ClassicalOptions& o) {
  if (!(o.upscale > 0.0f && o.upscale <= 8.0f)) invalid_argument("classical matcher: upscale {} outside (0, 8]", o.upscale);
  if (!(o.ratio > 0.0f && o.ratio <= 1.0f)) invalid_argument("classical matcher: ratio {} outside (0, 1]", o.ratio);
  if (!(o.akaze_threshold > 0.0f)) invalid_argument("classical matcher: AKAZE threshold {} must be positive", o.akaze_threshold);
  const Features s = detect(source, source_mask, o), t = detect(target, target_mask, o);
  std::vector<ImageMatch> out;
  if (s.points.size() < 2 || t.points.size() < 2) return out;
  const bool binary = o.detector == ClassicalOptions::Detector::kAkaze;
  cv::BFMatcher matcher(binary ? cv::NORM_HAMMING : cv::NORM_L2);
  const auto forward = ratio_matches(matcher, s.descriptors, t.descriptors, o.ratio);
  const auto backward = o.mutual ? ratio_matches(matcher, t.descriptors, s.descriptors, o.ratio)
                                 : std::vector<std::pair<int, float>>{};
  for (size_t i = 0; i < forward.size(); ++i) {
    const int j = forward[i].first;
    if (j < 0) continue;
    if (o.mutual && backward[j].first != static_cast<int>(i)) continue;
    const float ratio = o.mutual ? std::max(forward[i].second, backward[j].second) : forward[i].second;
    out.push_back({to_pixels(s.points[i].pt, o.upscale), to_pixels(t.points[j].pt, o.upscale), ratio});
  }
  return out;
}

std::vector<ViewCorrespondences> match_classical(const std::vector<SourceView>& sources,
                                                 const std::vector<TargetView>& targets,
                                                 const SourceGeometry& geometry, const ClassicalOptions& o) {
  validate_views(sources, targets);
  const TextureTwins twins(geometry, o.twins.min_separation);
  std::vector<ViewCorrespondences> views;
  for (size_t v = 0; v < sources.size(); ++v) {
    const cv::Mat tmask = target_mask(targets[v], v);
    const cv::Mat tmask_tolerant = dilate_mask(tmask, o.target_mask_dilate_px);
    const int view_size = std::max(tmask.cols, tmask.rows);
    ViewCorrespondences out;
    out.view = static_cast<int>(v);
    const auto matches = match_images(sources[v].colour, sources[v].mask, targets[v].image, tmask, o);
    std::vector<Correspondence> lifted_pairs;
    for (const ImageMatch& m : matches) {
      const int tx = static_cast<int>(m.target_px.x()), ty = static_cast<int>(m.target_px.y());
      if (tx < 0 || ty < 0 || tx >= tmask.cols || ty >= tmask.rows || !tmask_tolerant.at<uint8_t>(ty, tx)) continue;
      const auto lifted = lift_to_surface(sources[v], geometry, m.source_px, o.lift);
      if (!lifted) continue;
      lifted_pairs.push_back(make_correspondence(*lifted, m.target_px, std::clamp(1.0f - m.ratio, 0.0f, 1.0f)));
    }
    const size_t lifted_count = lifted_pairs.size();
    const bool may_seed = o.verify_locally && o.flow_seeds;
    const std::vector<Correspondence> detector_pairs = may_seed ? lifted_pairs : std::vector<Correspondence>{};
    out.pairs = o.verify_locally ? locally_verified(std::move(lifted_pairs), geometry, view_size, o.local)
                                 : std::move(lifted_pairs);
    size_t seed_count = 0;
    if (may_seed && (o.flow_below_verified <= 0 || static_cast<int>(out.pairs.size()) < o.flow_below_verified)) {
      // The detector's matches are verified again together with the seeds: either may support
      // the other, and the detector's set alone was too sparse to vouch for much.
      std::vector<Correspondence> pool = detector_pairs;
      const auto seeds = flow_seeds(sources[v], targets[v].image, tmask, geometry, o.flow, o.lift);
      seed_count = seeds.size();
      pool.insert(pool.end(), seeds.begin(), seeds.end());
      out.pairs = locally_verified(std::move(pool), geometry, view_size, o.local);
    }
    const size_t verified_count = out.pairs.size();
    for (int round = 0; o.verify_locally && round < o.guided.rounds; ++round) {
      auto added = guided_matches(sources[v], targets[v].image, tmask_tolerant, geometry, out.pairs, o.guided,
                                  o.local, o.lift);
      if (added.empty()) break;
      out.pairs.insert(out.pairs.end(), std::make_move_iterator(added.begin()), std::make_move_iterator(added.end()));
      out.pairs = locally_verified(std::move(out.pairs), geometry, view_size, o.local);
    }
    const size_t twin_moves = resolve_texture_twins(out.pairs, sources[v].camera, geometry, twins, o.twins);
    spdlog::debug("keypoints: classical view {}: {} matches, {} lifted, {} flow seeds, {} verified, {} after "
                  "guided matching, {} moved to a texture twin", v, matches.size(), lifted_count, seed_count,
                  verified_count, out.pairs.size(), twin_moves);
    views.push_back(std::move(out));
  }
  return views;
}

}  // namespace a3d::keypoints
