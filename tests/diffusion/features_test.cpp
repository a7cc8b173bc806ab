// MultiViewUNet::forward_features: the decoder feature maps the keypoints room reads, with shapes
// from the config's construction rule, and eps unchanged by asking for them.
#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/config.h"
#include "diffusion/unet.h"
#include "diffusion/weights.h"
#include "parity.h"

namespace a3d::diffusion {
namespace {

TEST(UNetFeatures, ShapesFollowTheDecoderAndEpsIsUnchanged) {
  const ModelConfig config = load_model_config(test::tiny_dir() + "/model.json");
  Weights weights = Weights::from_file(test::tiny_dir() + "/weights.safetensors");
  const MultiViewUNet unet(config.unet, weights);
  const UNetConfig& c = config.unet;
  const auto g = test::golden("tiny/unet_f4");
  const at::Tensor x = g.tensor("x");
  const int64_t n = x.size(0), frames = g.tensor("num_frames").item<int64_t>();
  const int last = unet.num_output_blocks() - 1;
  ASSERT_EQ(unet.num_output_blocks(), static_cast<int>(c.channel_mult.size() * (c.num_res_blocks + 1)));

  std::vector<at::Tensor> features;
  const std::vector<int> wanted{last, 0, static_cast<int>(c.num_res_blocks)};  // any order; the first level's end upsamples
  const at::Tensor eps = unet.forward_features(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"),
                                               frames, wanted, features);
  EXPECT_TRUE(at::equal(eps, unet.forward(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"), frames)));
  ASSERT_EQ(features.size(), 3u);
  const int64_t levels = static_cast<int64_t>(c.channel_mult.size());
  const int64_t deepest = x.size(2) >> (levels - 1);
  // output_blocks[last]: the first level's channels at the latent's size.
  EXPECT_EQ(features[0].sizes(), (std::vector<int64_t>{n, c.model_channels * c.channel_mult[0], x.size(2), x.size(3)}));
  // output_blocks[0]: the deepest level, no upsample yet.
  EXPECT_EQ(features[1].sizes(),
            (std::vector<int64_t>{n, c.model_channels * c.channel_mult.back(), deepest, deepest}));
  // output_blocks[num_res_blocks]: the deepest level's last block, upsampled by 2 (when levels > 1).
  const int64_t up = levels > 1 ? 2 * deepest : deepest;
  EXPECT_EQ(features[2].sizes(), (std::vector<int64_t>{n, c.model_channels * c.channel_mult.back(), up, up}));
  for (const at::Tensor& f : features) {
    EXPECT_EQ(f.scalar_type(), at::kFloat);
    EXPECT_TRUE(f.is_contiguous());
    EXPECT_TRUE(at::isfinite(f).all().item<bool>());
  }

  EXPECT_THROW(unet.forward_features(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"), frames,
                                     {last + 1}, features),
               Error);
}

// decoder_features stops after the last requested block; what it returns must be exactly what the
// whole pass computes for those blocks (the early stop changes nothing before it).
TEST(UNetFeatures, EarlyStopGivesTheSameMapsAsTheWholePass) {
  const ModelConfig config = load_model_config(test::tiny_dir() + "/model.json");
  Weights weights = Weights::from_file(test::tiny_dir() + "/weights.safetensors");
  const MultiViewUNet unet(config.unet, weights);
  const auto g = test::golden("tiny/unet_f4");
  const at::Tensor x = g.tensor("x");
  const int64_t frames = g.tensor("num_frames").item<int64_t>();
  const std::vector<int> wanted{3, 1};
  std::vector<at::Tensor> whole;
  unet.forward_features(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"), frames, wanted, whole);
  const std::vector<at::Tensor> early =
      unet.decoder_features(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"), frames, wanted);
  ASSERT_EQ(early.size(), wanted.size());
  for (size_t i = 0; i < wanted.size(); ++i) EXPECT_TRUE(at::equal(early[i], whole[i])) << "block " << wanted[i];

  EXPECT_THROW(unet.decoder_features(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"), frames, {}),
               Error);
  EXPECT_THROW(unet.decoder_features(x, g.tensor("timesteps"), g.tensor("context"), g.tensor("camera"), frames,
                                     {unet.num_output_blocks()}),
               Error);
}

}  // namespace
}  // namespace a3d::diffusion
