// Dense features from networks (docs/keypoints.md, "Dense features"): the resident MVDream UNet (no
// extra network) and an optional DINOv2 TorchScript file, fused as §3.5 describes. The matching
// itself is in features.h; these classes only turn images into FeatureMaps.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "diffusion/config.h"
#include "diffusion/unet.h"
#include "diffusion/vae.h"
#include "keypoints/features.h"

namespace a3d::keypoints {

struct DiffusionFeatureOptions {
  int input_size = 256;      // images are resized to input_size² before the VAE
  int64_t timestep = 261;    // DIFT's t (docs/keypoints.md); sd-dino uses 100
  // Decoder blocks whose outputs are the features (docs/keypoints.md, "Dense features"):
  // output_blocks[k] after its upsample, read through MultiViewUNet::forward_features. 5 is DIFT's
  // block (stride 16 after its upsample at 256 px); sd-dino uses 4 and 7. The pass stops after the
  // last of them (MultiViewUNet::decoder_features).
  std::vector<int> output_blocks{5};
  int grid = 64;             // features are upsampled bilinearly to grid × grid, then normalised
  uint64_t noise_seed = 42;  // one fixed noise tensor, so results are reproducible
  int64_t num_frames = 0;    // views per multi-view attention group; 0 = all images of a call
  bool random_weights = false;  // the UNet/VAE have seeded random weights (FeatureExtractor::trained)
};

// MVDream-UNet features: VAE posterior mean × scale factor, noised to `timestep` with a fixed
// noise tensor, one UNet pass with the views' cameras and a fixed text context, the outputs of the
// chosen decoder blocks. Each tapped map is
// L2-normalised, upsampled, normalised again and the maps concatenated with equal weight.
class DiffusionFeatureExtractor : public FeatureExtractor {
 public:
  // `context`: [1, T, context_dim] text embedding used for every image (e.g. of "" or of
  // "a photo of a <category>"). The UNet and VAE are borrowed and must outlive the extractor.
  DiffusionFeatureExtractor(const diffusion::MultiViewUNet& unet, const diffusion::AutoencoderKL& vae,
                            const diffusion::ScheduleConfig& schedule, at::Tensor context,
                            DiffusionFeatureOptions options = {});
  std::vector<FeatureMap> extract(const std::vector<cv::Mat>& images,
                                  const std::vector<render::Camera>& cameras) const override;
  std::string describe() const override;
  bool trained() const override { return !options_.random_weights; }
  const DiffusionFeatureOptions& options() const { return options_; }

 private:
  const diffusion::MultiViewUNet& unet_;
  const diffusion::AutoencoderKL& vae_;
  at::Tensor alphas_cumprod_;
  double scale_factor_;
  at::Tensor context_;
  DiffusionFeatureOptions options_;
};

// DINOv2 ViT-B/14 exported to TorchScript (docs/keypoints.md, "Dense features"): forward([N, 3, S,
// S] ImageNet-normalised) → block-11 tokens without CLS [N, (S/14)², C]. S is read from the file's
// manifest (<file>.json "input_size") and defaults to 840.
class DinoFeatureExtractor : public FeatureExtractor {
 public:
  static std::shared_ptr<DinoFeatureExtractor> load(const std::string& path, int input_size = 840, int grid = 60);
  ~DinoFeatureExtractor() override;
  std::vector<FeatureMap> extract(const std::vector<cv::Mat>& images,
                                  const std::vector<render::Camera>& cameras) const override;
  std::string describe() const override;

 private:
  struct Impl;
  explicit DinoFeatureExtractor(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Equal-weight fusion of two extractors (docs/keypoints.md, "Fusion"); the second map is resampled
// to the first's grid.
class FusedFeatureExtractor : public FeatureExtractor {
 public:
  FusedFeatureExtractor(std::shared_ptr<const FeatureExtractor> first, std::shared_ptr<const FeatureExtractor> second);
  std::vector<FeatureMap> extract(const std::vector<cv::Mat>& images,
                                  const std::vector<render::Camera>& cameras) const override;
  std::string describe() const override;
  bool trained() const override { return first_->trained() && second_->trained(); }

 private:
  std::shared_ptr<const FeatureExtractor> first_, second_;
};

// Bilinear resampling of a feature map to another grid (rows re-normalised).
FeatureMap resample_features(const FeatureMap& map, int height, int width);

}  // namespace a3d::keypoints
