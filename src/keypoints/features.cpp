#include "keypoints/features.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "keypoints/masks.h"

namespace a3d::keypoints {
namespace {

// Cells whose centre lies in the mask: the only candidates (docs/keypoints.md, "Matching"), which
// also keeps out the confident-but-meaningless matches of flat backgrounds.
std::vector<int> cells_in_mask(const FeatureMap& f, const cv::Mat& mask) {
  std::vector<int> cells;
  for (int r = 0; r < f.height; ++r) {
    for (int c = 0; c < f.width; ++c) {
      const Eigen::Vector2f p = f.cell_centre(r, c);
      const int x = std::clamp(static_cast<int>(p.x()), 0, mask.cols - 1);
      const int y = std::clamp(static_cast<int>(p.y()), 0, mask.rows - 1);
      if (mask.at<uint8_t>(y, x)) cells.push_back(r * f.width + c);
    }
  }
  return cells;
}

float dot(const float* a, const float* b, int n) {
  float s = 0;
  for (int i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}

// Best candidate cell by cosine (unit-norm rows); first index wins ties.
std::pair<int, float> best_cell(const float* query, const FeatureMap& f, const std::vector<int>& candidates) {
  int best = -1;
  float best_sim = -std::numeric_limits<float>::infinity();
  for (int cell : candidates) {
    const float s = dot(query, f.data.data() + static_cast<size_t>(cell) * f.channels, f.channels);
    if (s > best_sim) best_sim = s, best = cell;
  }
  return {best, best_sim};
}

}  // namespace

Eigen::Vector2f FeatureMap::cell_centre(int r, int c) const {
  return {(c + 0.5f) * static_cast<float>(image_width) / width, (r + 0.5f) * static_cast<float>(image_height) / height};
}

Eigen::Vector2i FeatureMap::cell_of(const Eigen::Vector2f& p) const {
  const int c = static_cast<int>(std::floor(p.x() * width / static_cast<float>(image_width)));
  const int r = static_cast<int>(std::floor(p.y() * height / static_cast<float>(image_height)));
  return {std::clamp(c, 0, width - 1), std::clamp(r, 0, height - 1)};
}

void FeatureMap::normalise_rows() {
  for (int i = 0; i < height * width; ++i) {
    float* row = data.data() + static_cast<size_t>(i) * channels;
    const float n = std::sqrt(dot(row, row, channels));
    if (n > 0) for (int k = 0; k < channels; ++k) row[k] /= n;
  }
}

void FeatureMap::validate(const char* what) const {
  if (height <= 0 || width <= 0 || channels <= 0)
    invalid_argument("{}: feature grid {}x{}x{} is empty", what, height, width, channels);
  if (image_width <= 0 || image_height <= 0)
    invalid_argument("{}: feature map covers an image of size {}x{}", what, image_width, image_height);
  if (data.size() != static_cast<size_t>(height) * width * channels)
    invalid_argument("{}: feature map holds {} floats, expected {}x{}x{}", what, data.size(), height, width, channels);
}

FeatureMap fuse_features(const FeatureMap& a, const FeatureMap& b) {
  a.validate("fuse features (first)");
  b.validate("fuse features (second)");
  if (a.height != b.height || a.width != b.width)
    invalid_argument("fuse features: grids differ ({}x{} vs {}x{})", a.height, a.width, b.height, b.width);
  FeatureMap na = a, nb = b;
  na.normalise_rows();
  nb.normalise_rows();
  FeatureMap out;
  out.height = a.height, out.width = a.width, out.channels = a.channels + b.channels;
  out.image_width = a.image_width, out.image_height = a.image_height;
  out.data.resize(static_cast<size_t>(out.height) * out.width * out.channels);
  const float half = 1.0f / std::sqrt(2.0f);
  for (int i = 0; i < out.height * out.width; ++i) {
    float* dst = out.data.data() + static_cast<size_t>(i) * out.channels;
    const float* pa = na.data.data() + static_cast<size_t>(i) * a.channels;
    const float* pb = nb.data.data() + static_cast<size_t>(i) * b.channels;
    for (int k = 0; k < a.channels; ++k) dst[k] = half * pa[k];
    for (int k = 0; k < b.channels; ++k) dst[a.channels + k] = half * pb[k];
  }
  return out;
}

std::vector<Eigen::Vector2f> farthest_point_samples(const cv::Mat& mask, int count) {
  if (mask.empty() || mask.type() != CV_8UC1) invalid_argument("farthest point sampling: mask must be CV_8UC1");
  if (count < 0) invalid_argument("farthest point sampling: count {} is negative", count);
  std::vector<Eigen::Vector2f> pixels;
  Eigen::Vector2d centroid(0, 0);
  for (int y = 0; y < mask.rows; ++y)
    for (int x = 0; x < mask.cols; ++x)
      if (mask.at<uint8_t>(y, x)) {
        pixels.emplace_back(x + 0.5f, y + 0.5f);
        centroid += Eigen::Vector2d(x + 0.5, y + 0.5);
      }
  std::vector<Eigen::Vector2f> out;
  if (pixels.empty() || count == 0) return out;
  centroid /= static_cast<double>(pixels.size());
  size_t current = 0;
  double best = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < pixels.size(); ++i) {
    const double d = (pixels[i].cast<double>() - centroid).squaredNorm();
    if (d < best) best = d, current = i;
  }
  std::vector<float> dist(pixels.size(), std::numeric_limits<float>::infinity());
  const size_t n = std::min<size_t>(count, pixels.size());
  for (size_t k = 0; k < n; ++k) {
    out.push_back(pixels[current]);
    size_t next = 0;
    float far = -1;
    for (size_t i = 0; i < pixels.size(); ++i) {
      dist[i] = std::min(dist[i], (pixels[i] - pixels[current]).squaredNorm());
      if (dist[i] > far) far = dist[i], next = i;
    }
    current = next;
  }
  return out;
}

std::vector<FeatureMatch> match_features(const FeatureMap& source, const cv::Mat& source_mask,
                                         const FeatureMap& target, const cv::Mat& target_mask,
                                         const std::vector<Eigen::Vector2f>& queries, const FeatureMatchOptions& o) {
  source.validate("source features");
  target.validate("target features");
  if (source.channels != target.channels)
    invalid_argument("feature matching: source has {} channels, target {}", source.channels, target.channels);
  const std::vector<int> target_cells = cells_in_mask(target, target_mask);
  const std::vector<int> source_cells = cells_in_mask(source, source_mask);
  std::vector<FeatureMatch> out;
  if (target_cells.empty() || source_cells.empty()) return out;
  for (const Eigen::Vector2f& q : queries) {
    const Eigen::Vector2i qc = source.cell_of(q);
    const auto [tcell, sim] = best_cell(source.cell(qc.y(), qc.x()), target, target_cells);
    if (tcell < 0 || sim < o.min_similarity) continue;
    FeatureMatch m;
    m.source_px = q;
    m.target_px = target.cell_centre(tcell / target.width, tcell % target.width);
    m.similarity = sim;
    m.passed_cycle = true;
    if (o.mutual) {
      const auto [scell, back_sim] = best_cell(target.data.data() + static_cast<size_t>(tcell) * target.channels,
                                               source, source_cells);
      (void)back_sim;
      const int dr = std::abs(scell / source.width - qc.y()), dc = std::abs(scell % source.width - qc.x());
      m.passed_cycle = std::max(dr, dc) <= o.cycle_tolerance_cells;
      if (!m.passed_cycle) continue;
    }
    out.push_back(m);
  }
  return out;
}

std::vector<ViewCorrespondences> correspond_features(const std::vector<SourceView>& sources,
                                                     const std::vector<TargetView>& targets,
                                                     const SourceGeometry& geometry,
                                                     const std::vector<FeatureMap>& source_features,
                                                     const std::vector<FeatureMap>& target_features,
                                                     const FeatureMatchOptions& o) {
  validate_views(sources, targets);
  if (source_features.size() != sources.size() || target_features.size() != targets.size())
    invalid_argument("feature correspondences: {} views but {} source and {} target feature maps", sources.size(),
                     source_features.size(), target_features.size());
  if (o.query_count <= 0) invalid_argument("feature correspondences: query count {} must be positive", o.query_count);
  if (!(o.confidence_floor < 1.0f)) invalid_argument("feature correspondences: confidence floor {} must be below 1", o.confidence_floor);
  std::vector<ViewCorrespondences> views;
  for (size_t v = 0; v < sources.size(); ++v) {
    const cv::Mat tmask = target_mask(targets[v], v);
    // Queries come from pixels that carry a triangle, so every query can be lifted.
    const cv::Mat smask = (sources[v].mask != 0) & (sources[v].triangle_ids >= 0);
    const auto queries = farthest_point_samples(smask, o.query_count);
    const auto matches = match_features(source_features[v], smask, target_features[v], tmask, queries, o);
    ViewCorrespondences out;
    out.view = static_cast<int>(v);
    for (const FeatureMatch& m : matches) {
      const auto lifted = lift_to_surface(sources[v], geometry, m.source_px, o.lift);
      if (!lifted) continue;
      out.pairs.push_back(make_correspondence(
          *lifted, m.target_px,
          std::clamp((m.similarity - o.confidence_floor) / (1.0f - o.confidence_floor), 0.0f, 1.0f)));
    }
    spdlog::debug("keypoints: features view {}: {} queries, {} matches, {} lifted", v, queries.size(), matches.size(),
                  out.pairs.size());
    views.push_back(std::move(out));
  }
  return views;
}

std::vector<FeatureMap> extract_source_features(const FeatureExtractor& extractor,
                                                const std::vector<SourceView>& sources) {
  std::vector<cv::Mat> images;
  std::vector<render::Camera> cameras;
  for (const SourceView& s : sources) {
    images.push_back(s.colour);
    cameras.push_back(s.camera);
  }
  return extractor.extract(images, cameras);
}

std::vector<ViewCorrespondences> match_features_with(const FeatureExtractor& extractor,
                                                     const std::vector<SourceView>& sources,
                                                     const std::vector<TargetView>& targets,
                                                     const SourceGeometry& geometry, const FeatureMatchOptions& o,
                                                     const std::vector<FeatureMap>* source_features) {
  validate_views(sources, targets);
  std::vector<cv::Mat> target_images;
  std::vector<render::Camera> cameras;
  for (size_t v = 0; v < sources.size(); ++v) {
    target_images.push_back(targets[v].image);
    cameras.push_back(sources[v].camera);
  }
  const auto extracted = source_features ? std::vector<FeatureMap>{} : extract_source_features(extractor, sources);
  const auto target_features = extractor.extract(target_images, cameras);
  return correspond_features(sources, targets, geometry, source_features ? *source_features : extracted,
                             target_features, o);
}

}  // namespace a3d::keypoints
