// Diffusion features on the tiny seeded-random MVDream model: shapes, determinism, the wiring into
// matching, and bad configuration.
#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "diffusion/weights.h"
#include "keypoints/features_torch.h"

namespace a3d::keypoints {
namespace {

struct TinyModel {
  diffusion::ModelConfig config = diffusion::named_model_config("tiny");
  diffusion::Weights weights = diffusion::Weights::random(11);
  diffusion::MultiViewUNet unet{config.unet, weights};
  diffusion::AutoencoderKL vae{config.vae, weights};
  at::Tensor context = at::randn({1, 7, config.unet.context_dim}, at::detail::createCPUGenerator(5));
};

TinyModel& tiny() {
  static TinyModel model;
  return model;
}

cv::Mat pattern_image(int size, uint32_t seed) {
  cv::Mat img(size, size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(img, img, cv::Size(5, 5), 1.5);
  return img;
}

std::vector<render::Camera> cameras(int n, int size) {
  render::OrbitSpec spec;
  spec.width = spec.height = size;
  for (int i = 0; i < n; ++i) spec.azimuths_deg.push_back(90.0f * i);
  return render::orbit_cameras(spec);
}

DiffusionFeatureOptions tiny_options() {
  DiffusionFeatureOptions o;
  o.input_size = 64;
  o.grid = 16;
  const int blocks = tiny().unet.num_output_blocks();
  // The middle level's middle block (64 channels, stride 2) and the last block (32, stride 1).
  o.output_blocks = {blocks - 5, blocks - 1};
  return o;
}

TEST(DiffusionFeatures, ShapesAreOneUnitNormGridPerImage) {
  const DiffusionFeatureExtractor ex(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, tiny_options());
  const std::vector<cv::Mat> images = {pattern_image(96, 1), pattern_image(96, 2), pattern_image(96, 3), pattern_image(96, 4)};
  const auto maps = ex.extract(images, cameras(4, 96));
  ASSERT_EQ(maps.size(), 4u);
  for (const FeatureMap& m : maps) {
    EXPECT_EQ(m.height, 16);
    EXPECT_EQ(m.width, 16);
    EXPECT_EQ(m.image_width, 96);
    // Channels: the two tapped blocks' widths (tiny: 64 at stride 2, 32 at stride 1).
    EXPECT_EQ(m.channels, 64 + 32);
    for (int i = 0; i < 16 * 16; ++i) {
      double norm = 0;
      for (int k = 0; k < m.channels; ++k) norm += double(m.data[i * m.channels + k]) * m.data[i * m.channels + k];
      ASSERT_NEAR(norm, 1.0, 1e-4);
    }
  }
  EXPECT_NE(maps[0].data, maps[1].data);
  EXPECT_NE(ex.describe().find("t=261"), std::string::npos);
}

TEST(DiffusionFeatures, DecoderBlockOutputsAreTheDefaultTap) {
  DiffusionFeatureOptions o;
  o.input_size = 64;
  o.grid = 16;
  const int blocks = tiny().unet.num_output_blocks();
  o.output_blocks = {blocks - 2, blocks - 1};
  const DiffusionFeatureExtractor ex(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o);
  EXPECT_NE(ex.describe().find("output_blocks"), std::string::npos) << ex.describe();
  const std::vector<cv::Mat> images = {pattern_image(96, 1), pattern_image(96, 2)};
  const auto maps = ex.extract(images, cameras(2, 96));
  // The channels are those of the two blocks' maps as the UNet reports them.
  c10::InferenceMode inference;
  const auto& cfg = tiny().unet.config();
  std::vector<at::Tensor> direct;
  tiny().unet.forward_features(at::zeros({2, cfg.in_channels, 8, 8}), at::full({2}, 261, at::kLong),
                               tiny().context.expand({2, tiny().context.size(1), tiny().context.size(2)}).contiguous(),
                               cfg.camera_dim > 0 ? std::optional<at::Tensor>(at::zeros({2, cfg.camera_dim})) : std::nullopt,
                               2, o.output_blocks, direct);
  ASSERT_EQ(direct.size(), 2u);
  ASSERT_EQ(maps.size(), 2u);
  for (const FeatureMap& m : maps) {
    EXPECT_EQ(m.height, 16);
    EXPECT_EQ(m.channels, direct[0].size(1) + direct[1].size(1));
    for (int i = 0; i < 16 * 16; ++i) {
      double norm = 0;
      for (int k = 0; k < m.channels; ++k) norm += double(m.data[i * m.channels + k]) * m.data[i * m.channels + k];
      ASSERT_NEAR(norm, 1.0, 1e-4);
    }
  }
  EXPECT_EQ(ex.extract(images, cameras(2, 96))[1].data, maps[1].data);
  EXPECT_NE(maps[0].data, maps[1].data);
  o.output_blocks = {blocks};
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o), Error);
  o.output_blocks = {};
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o), Error);
}

TEST(DiffusionFeatures, DeterministicAcrossCalls) {
  const DiffusionFeatureExtractor ex(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, tiny_options());
  const std::vector<cv::Mat> images = {pattern_image(64, 7), pattern_image(64, 8)};
  const auto a = ex.extract(images, cameras(2, 64));
  const auto b = ex.extract(images, cameras(2, 64));
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].data, b[i].data);
  // Another noise seed gives other features.
  auto o = tiny_options();
  o.noise_seed = 43;
  const DiffusionFeatureExtractor other(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o);
  EXPECT_NE(other.extract(images, cameras(2, 64))[0].data, a[0].data);
}

TEST(DiffusionFeatures, IdenticalSourceAndTargetMatchThemselves) {
  const auto ex = std::make_shared<DiffusionFeatureExtractor>(tiny().unet, tiny().vae, tiny().config.schedule,
                                                              tiny().context, tiny_options());
  // One view: a textured disc on white, as source render (with a flat-triangle id buffer) and target.
  const int size = 64;
  cv::Mat colour(size, size, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::Mat mask = cv::Mat::zeros(size, size, CV_8UC1);
  cv::circle(mask, cv::Point(32, 32), 24, cv::Scalar(255), cv::FILLED);
  pattern_image(size, 9).copyTo(colour, mask);
  SourceView s;
  s.colour = colour;
  s.mask = mask;
  s.triangle_ids = cv::Mat(size, size, CV_32SC1, cv::Scalar(-1));
  s.triangle_ids.setTo(0, mask);
  s.barycentrics = cv::Mat(size, size, CV_32FC2, cv::Scalar(0.3f, 0.3f));
  s.camera = cameras(1, size)[0];
  FeatureMatchOptions o;
  o.query_count = 20;
  const auto views = match_features_with(*ex, {s}, {{colour, mask}}, {}, o);
  ASSERT_EQ(views.size(), 1u);
  ASSERT_GE(views[0].pairs.size(), 14u);
  const FeatureMap grid = ex->extract({colour}, {s.camera})[0];
  int checked = 0;
  for (const Correspondence& c : views[0].pairs) {
    const Eigen::Vector2i cell = grid.cell_of(c.source_px);
    const Eigen::Vector2f centre = grid.cell_centre(cell.y(), cell.x());
    // A query whose cell centre is off the disc cannot match its own (masked-out) cell.
    if (!mask.at<uint8_t>(static_cast<int>(centre.y()), static_cast<int>(centre.x()))) continue;
    ++checked;
    EXPECT_EQ(c.target_px, centre);
    EXPECT_NEAR(c.confidence, 1.0f, 1e-4f);
  }
  EXPECT_GE(checked, 14);

  // Source features extracted once and passed in give exactly the same correspondences; a wrong
  // count of them is refused.
  const std::vector<FeatureMap> source_features = extract_source_features(*ex, {s});
  const auto reused = match_features_with(*ex, {s}, {{colour, mask}}, {}, o, &source_features);
  ASSERT_EQ(reused.size(), 1u);
  ASSERT_EQ(reused[0].pairs.size(), views[0].pairs.size());
  for (size_t i = 0; i < reused[0].pairs.size(); ++i) {
    EXPECT_EQ(reused[0].pairs[i].source_px, views[0].pairs[i].source_px);
    EXPECT_EQ(reused[0].pairs[i].target_px, views[0].pairs[i].target_px);
  }
  const std::vector<FeatureMap> two = {source_features[0], source_features[0]};
  EXPECT_THROW(match_features_with(*ex, {s}, {{colour, mask}}, {}, o, &two), Error);
}

TEST(DiffusionFeatures, BadConfigurationIsRejected) {
  auto o = tiny_options();
  o.output_blocks = {tiny().unet.num_output_blocks()};
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o), Error);
  o.output_blocks = {};
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o), Error);
  o = tiny_options();
  o.input_size = 48;  // not a multiple of 32 (VAE 8 × UNet 4)
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o), Error);
  o = tiny_options();
  o.timestep = 1000;
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o), Error);
  EXPECT_THROW(DiffusionFeatureExtractor(tiny().unet, tiny().vae, tiny().config.schedule, at::zeros({1, 7, 3}),
                                         tiny_options()),
               Error);
  const DiffusionFeatureExtractor ex(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, tiny_options());
  EXPECT_THROW(ex.extract({pattern_image(64, 1)}, cameras(2, 64)), Error);
  o = tiny_options();
  o.num_frames = 2;
  const DiffusionFeatureExtractor grouped(tiny().unet, tiny().vae, tiny().config.schedule, tiny().context, o);
  EXPECT_THROW(grouped.extract({pattern_image(64, 1), pattern_image(64, 2), pattern_image(64, 3)}, cameras(3, 64)), Error);
}

TEST(FeatureResampling, BilinearResampleKeepsUnitNormAndConstantMaps) {
  FeatureMap m;
  m.height = m.width = 4;
  m.channels = 3;
  m.image_width = m.image_height = 32;
  for (int i = 0; i < 16; ++i) m.data.insert(m.data.end(), {0.6f, 0.8f, 0.0f});
  const FeatureMap r = resample_features(m, 9, 7);
  EXPECT_EQ(r.height, 9);
  EXPECT_EQ(r.width, 7);
  for (int i = 0; i < 63; ++i) {
    EXPECT_NEAR(r.data[3 * i], 0.6f, 1e-5f);
    EXPECT_NEAR(r.data[3 * i + 1], 0.8f, 1e-5f);
  }
}

}  // namespace
}  // namespace a3d::keypoints
