// SuperAnimal-Quadruped (DeepLabCut model zoo, top-down HRNet-W32 or ResNet-50) as a TorchScript
// file the deployer exports with tools/export_superanimal.py (docs/keypoints.md, "SuperAnimal
// keypoints"). This header is torch-free: pre-processing (crop with context, normalisation),
// heatmap decoding and the pairing of render and target keypoints are plain functions; the network
// lives behind SuperAnimalDetector.
//
// Licence: the SuperAnimal weights are for research / non-commercial use only (docs/keypoints.md).
// The service never bundles them; the deployer supplies the exported file.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "keypoints/correspondence.h"
#include "keypoints/lifting.h"

namespace a3d::keypoints {

inline constexpr int kSuperAnimalKeypoints = 39;

// The 39 names in output-channel order (docs/keypoints.md "SuperAnimal keypoints"; the dataset's
// own spelling "thai" = thigh).
const std::array<std::string_view, kSuperAnimalKeypoints>& superanimal_keypoint_names();
// Left/right partner of keypoint k (the "pair" column), −1 for midline points.
int superanimal_partner(int k);
// Articulate3D's group of keypoint k: jaw, face, neck, body, front_left_leg, ...
// (docs/keypoints.md, "SuperAnimal keypoints").
std::string_view superanimal_group(int k);
int superanimal_index(std::string_view name);  // −1 if unknown

// The square crop around a box, and the map back: image = crop · scale + offset (the top-down crop
// of docs/keypoints.md, "SuperAnimal keypoints").
struct CropBox {
  int x1 = 0, y1 = 0;  // top-left corner of the square in image pixels (before clipping)
  int side = 0;        // square side in image pixels
  int crop_size = 256; // network input side
  float scale() const { return static_cast<float>(side) / static_cast<float>(crop_size); }
  Eigen::Vector2f to_image(const Eigen::Vector2f& crop_px) const;
  Eigen::Vector2f to_crop(const Eigen::Vector2f& image_px) const;
};

// Tight box of the mask, padded by `pad_fraction` of its longer side on each side, made square
// around its centre with integer corners. Throws kInvalidArgument for an empty mask.
CropBox crop_box_for_mask(const cv::Mat& mask, float pad_fraction = 0.1f, int crop_size = 256);

// The crop as RGB8 crop_size × crop_size: bilinear resize of the square, zeros outside the image.
cv::Mat crop_with_context(const cv::Mat& rgb, const CropBox& box);

// Normalisation of an RGB8 crop into planar float CHW: (value/255 − mean) / std, ImageNet's
// constants by default.
void normalise_crop(const cv::Mat& crop_rgb, float* chw_out,
                    const std::array<float, 3>& mean = {0.485f, 0.456f, 0.406f},
                    const std::array<float, 3>& std = {0.229f, 0.224f, 0.225f});

struct DetectedKeypoint {
  Eigen::Vector2f px{0, 0};  // corner convention (crop pixels from decode_heatmaps, image pixels from detect)
  float score = 0;           // heatmap peak clipped to [0, 1]
};

struct HeatmapLayout {
  int keypoints = kSuperAnimalKeypoints, height = 64, width = 64;
  int stride = 4;                // crop pixels per heatmap cell
  float locref_std = 7.2801f;    // ResNet-50 offset scale (unused without locref)
  bool refine_peak = false;      // optional quadratic sub-cell refinement (a deviation from DLC)
};

// Spec §1.5: flattened argmax per plane (ties → first index), score clipped to [0, 1], crop
// coordinates (ix·S + S/2 + dx, iy·S + S/2 + dy). `locref` ([2K, H, W], interleaved dx, dy per
// keypoint, or null) adds the ResNet-50 offsets.
std::vector<DetectedKeypoint> decode_heatmaps(const float* heatmaps, const HeatmapLayout& layout,
                                              const float* locref = nullptr);

struct KeypointSet {
  std::array<DetectedKeypoint, kSuperAnimalKeypoints> keypoints;  // image pixels
  CropBox box;
};

// What an exported file declares (the manifest written by tools/export_superanimal.py beside the
// .pt; defaults = HRNet-W32 when there is no manifest).
struct SuperAnimalManifest {
  std::string architecture = "hrnet_w32";
  int input_size = 256;
  int stride = 4;
  float locref_std = 7.2801f;
  std::array<float, 3> mean{0.485f, 0.456f, 0.406f};
  std::array<float, 3> std{0.229f, 0.224f, 0.225f};
  std::string source_sha256;
};

class SuperAnimalDetector {
 public:
  // `path`: the TorchScript file, or a directory holding superanimal_quadruped.pt (or a model.json
  // whose "keypoints": {"superanimal_quadruped": "<file>"} names it). Throws kNotFound for a missing
  // file, kInvalidArgument for a file that is not a TorchScript module with the expected contract.
  // Runs on libtorch's intra-op pool as the process configured it (core/threads.h).
  static std::shared_ptr<SuperAnimalDetector> load(const std::string& path);
  ~SuperAnimalDetector();
  SuperAnimalDetector(const SuperAnimalDetector&) = delete;
  SuperAnimalDetector& operator=(const SuperAnimalDetector&) = delete;

  const SuperAnimalManifest& manifest() const;
  const std::string& path() const;

  // Raw network on RGB8 crops of input_size²: heatmaps [N, 39, H, W] (and locref [N, 78, H, W]
  // for ResNet-50, else empty), row-major floats.
  struct NetworkOutput {
    HeatmapLayout layout;
    std::vector<float> heatmaps, locref;
  };
  NetworkOutput run_crops(const std::vector<cv::Mat>& crops_rgb) const;

  // Top-down detection on whole images (RGB/RGBA8) with their foreground masks, one batch.
  std::vector<KeypointSet> detect(const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& masks,
                                  float pad_fraction = 0.1f) const;

 private:
  struct Impl;
  explicit SuperAnimalDetector(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

struct SuperAnimalPairingOptions {
  float min_score = 0.4f;          // both render and target scores must reach it
  int target_mask_dilate_px = 3;   // target keypoints must lie in the dilated target mask
  // Views within this many degrees of head-on or tail-on get their weights multiplied by
  // head_on_weight (side-view training bias, docs/keypoints.md "SuperAnimal pairs"). `forward` =
  // the asset's facing direction in the world frame the cameras see (+Z for glTF animals).
  float head_on_deg = 30.0f;
  float head_on_weight = 0.5f;
  Eigen::Vector3f forward{0, 0, 1};
  // Left/right consistency: per symmetric group, swap the target's left/right labels when that
  // moves the group's target points closer to their render points by more than this fraction.
  bool fix_left_right = true;
  float swap_gain = 0.3f;
  std::vector<std::string> exclude;  // keypoint names never used (e.g. antlers)
  LiftOptions lift;
};

// Symmetric groups for left/right handling: each is a list of (left, right) keypoint index pairs.
const std::vector<std::vector<std::pair<int, int>>>& superanimal_symmetric_groups();

// Pairs keypoint k of render v with keypoint k of target v (docs/keypoints.md, "SuperAnimal
// pairs"), lifting the render side. `source_sets` and `target_sets` are the detections of the
// source and target views, in order.
std::vector<ViewCorrespondences> pair_superanimal(const std::vector<SourceView>& sources,
                                                  const std::vector<TargetView>& targets,
                                                  const SourceGeometry& geometry,
                                                  const std::vector<KeypointSet>& source_sets,
                                                  const std::vector<KeypointSet>& target_sets,
                                                  const SuperAnimalPairingOptions& options = {});

// The source renders' detections (what match_superanimal detects, for callers that reuse them).
std::vector<KeypointSet> detect_source_keypoints(const SuperAnimalDetector& detector,
                                                 const std::vector<SourceView>& sources);

// Detect on all 2·V images in one batch (or only on the targets when `source_sets` gives the
// renders' detections, one per source view) and pair them.
std::vector<ViewCorrespondences> match_superanimal(const SuperAnimalDetector& detector,
                                                   const std::vector<SourceView>& sources,
                                                   const std::vector<TargetView>& targets,
                                                   const SourceGeometry& geometry,
                                                   const SuperAnimalPairingOptions& options = {},
                                                   const std::vector<KeypointSet>* source_sets = nullptr);

}  // namespace a3d::keypoints
