// Dense-feature correspondences (docs/keypoints.md, "Dense features" and "Matching"), the
// torch-free half: feature maps as plain arrays, farthest-point sampling of query points on the
// render's foreground, cosine matching restricted to the target foreground with a mutual (cycle)
// check and a similarity floor. features_torch.h fills FeatureMaps from the MVDream UNet (and
// optional DINOv2).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"
#include "keypoints/lifting.h"

namespace a3d::keypoints {

// A grid of descriptors over an image: cell (r, c) covers image pixels
// [c·W/width, (c+1)·W/width) × [r·H/height, (r+1)·H/height) of an image_width × image_height image.
struct FeatureMap {
  int height = 0, width = 0, channels = 0;
  int image_width = 0, image_height = 0;
  std::vector<float> data;  // [height·width, channels], row-major

  const float* cell(int r, int c) const { return data.data() + (static_cast<size_t>(r) * width + c) * channels; }
  Eigen::Vector2f cell_centre(int r, int c) const;  // image pixels
  Eigen::Vector2i cell_of(const Eigen::Vector2f& image_px) const;  // clamped to the grid
  void normalise_rows();  // each descriptor to unit L2 norm (zero rows stay zero)
  void validate(const char* what) const;  // sizes consistent, throws kInvalidArgument
};

// Fusion (docs/keypoints.md): L2-normalise each map's descriptors, concatenate, scale by 1/√2 so
// the result is unit-norm and its cosine is the equal-weight mean of the two cosines. Grids must
// match.
FeatureMap fuse_features(const FeatureMap& a, const FeatureMap& b);

// Farthest-point sampling over the foreground pixels of `mask` (CV_8UC1), deterministic: starts
// at the foreground pixel nearest the mask centroid. Returns pixel centres, at most `count`.
std::vector<Eigen::Vector2f> farthest_point_samples(const cv::Mat& mask, int count);

struct FeatureMatchOptions {
  int query_count = 50;          // FPS queries per view (the authors use 25–110)
  float min_similarity = 0.3f;   // cosine floor (docs/keypoints.md, "Matching")
  bool mutual = true;            // cycle check (docs/keypoints.md, "Matching")
  int cycle_tolerance_cells = 1; // the round trip must land within this many cells of the query
  // Confidence = (sim − confidence_floor) / (1 − confidence_floor), clipped (docs/keypoints.md,
  // "Matching").
  float confidence_floor = 0.3f;
  LiftOptions lift;
};

struct FeatureMatch {
  Eigen::Vector2f source_px, target_px;  // image pixels; target = matched cell centre
  float similarity = 0;
  bool passed_cycle = false;
};

// For each query: best target cell inside `target_mask` by cosine (descriptors must be unit-norm);
// with `mutual`, the matched cell's best source cell inside `source_mask` must be within the
// tolerance of the query's cell. Only kept pairs are returned (similarity ≥ floor, cycle passed).
std::vector<FeatureMatch> match_features(const FeatureMap& source, const cv::Mat& source_mask,
                                         const FeatureMap& target, const cv::Mat& target_mask,
                                         const std::vector<Eigen::Vector2f>& queries,
                                         const FeatureMatchOptions& options = {});

// A source of dense features (features_torch.h: MVDream UNet decoder taps, DINOv2, or both fused).
// `extract` gets every image of a request at once (the UNet runs the views of one image set
// jointly), RGB/RGBA8 of one size, with the camera of each image; it returns one unit-norm map
// per image, covering that image.
class FeatureExtractor {
 public:
  virtual ~FeatureExtractor() = default;
  virtual std::vector<FeatureMap> extract(const std::vector<cv::Mat>& images,
                                          const std::vector<render::Camera>& cameras) const = 0;
  virtual std::string describe() const = 0;  // e.g. "MVDream UNet output_blocks[5], t=261"
  // False for features of seeded random weights (an init-weights model): they run, but match
  // nothing, so the automatic method choice passes them over.
  virtual bool trained() const { return true; }
};

// Queries, matching and lifting over all views, from precomputed per-view feature maps.
std::vector<ViewCorrespondences> correspond_features(const std::vector<SourceView>& sources,
                                                     const std::vector<TargetView>& targets,
                                                     const SourceGeometry& geometry,
                                                     const std::vector<FeatureMap>& source_features,
                                                     const std::vector<FeatureMap>& target_features,
                                                     const FeatureMatchOptions& options = {});

// The source renders' features as one multi-view set (what match_features_with extracts, for
// callers that reuse them across targets).
std::vector<FeatureMap> extract_source_features(const FeatureExtractor& extractor,
                                                const std::vector<SourceView>& sources);

// Extracts the targets' features (and the source renders', unless `source_features` gives them:
// one map per source view, from the same extractor) and corresponds them.
std::vector<ViewCorrespondences> match_features_with(const FeatureExtractor& extractor,
                                                     const std::vector<SourceView>& sources,
                                                     const std::vector<TargetView>& targets,
                                                     const SourceGeometry& geometry,
                                                     const FeatureMatchOptions& options = {},
                                                     const std::vector<FeatureMap>* source_features = nullptr);

}  // namespace a3d::keypoints
