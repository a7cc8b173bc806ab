// Shape generality on "tiny2", a config unlike the goldens' (3 levels with odd multipliers, 8-dim
// heads, depth-2 transformers, 3 views, a VAE with an extra attention level, a "last"-layer text
// tower). Without reference outputs, the tests check invariants the architecture guarantees.
#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/config.h"
#include "diffusion/model.h"
#include "parity.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

constexpr int64_t kFrames = 3;

class Tiny2 : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { model_ = new MvDreamModel(MvDreamModel::random(named_model_config("tiny2"), 7)); }
  static void TearDownTestSuite() {
    delete model_;
    model_ = nullptr;
  }
  static const MultiViewUNet& unet() { return model_->unet(); }
  static MvDreamModel* model_;

  struct Batch {
    at::Tensor x, t, ctx, cam;
  };
  static Batch batch(int64_t n, uint64_t seed) {
    at::manual_seed(seed);
    const UNetConfig& c = model_->config().unet;
    return {at::randn({n, c.in_channels, 8, 8}), at::randint(0, 1000, {n}, at::kLong),
            at::randn({n, 77, c.context_dim}), at::randn({n, c.camera_dim})};
  }
};
MvDreamModel* Tiny2::model_ = nullptr;

TEST_F(Tiny2, PermutingViewsWithTheirCamerasPermutesTheOutput) {
  const Batch b = batch(2 * kFrames, 1);
  const at::Tensor eps = unet().forward(b.x, b.t, b.ctx, b.cam, kFrames);
  ASSERT_EQ(eps.sizes(), b.x.sizes());
  // Rotate the views inside group 0 and swap two inside group 1.
  const at::Tensor perm = at::tensor({1, 2, 0, 4, 3, 5}, at::kLong);
  const at::Tensor permuted = unet().forward(b.x.index_select(0, perm), b.t.index_select(0, perm),
                                             b.ctx.index_select(0, perm), b.cam.index_select(0, perm), kFrames);
  EXPECT_TRUE(at::allclose(permuted, eps.index_select(0, perm), 1e-4, 1e-5));
}

TEST_F(Tiny2, ABatchOfTwoGroupsEqualsTwoBatchesOfOne) {
  const Batch b = batch(2 * kFrames, 2);
  const at::Tensor both = unet().forward(b.x, b.t, b.ctx, b.cam, kFrames);
  for (int64_t g = 0; g < 2; ++g) {
    auto part = [&](const at::Tensor& t) { return t.narrow(0, g * kFrames, kFrames); };
    const at::Tensor one = unet().forward(part(b.x), part(b.t), part(b.ctx), part(b.cam), kFrames);
    EXPECT_TRUE(at::allclose(one, part(both), 1e-4, 1e-5)) << "group " << g;
  }
}

// Another batch size lets oneDNN sum in another order: features of magnitude ~15 then differ by
// up to ~1e-4, i.e. a few 1e-6 of their peak.
double max_error_relative_to_peak(const at::Tensor& a, const at::Tensor& b) {
  return (a - b).abs().max().item<double>() / b.abs().max().item<double>();
}

// A hook-less batch of more frames than one pass holds (16·32² latent pixels) runs as several
// passes: eps and the decoder features equal those of each frame run alone.
TEST_F(Tiny2, ALargeBatchRunsInPassesWithTheSameResult) {
  at::manual_seed(21);
  const UNetConfig& c = model_->config().unet;
  const int64_t frames = 6, n = frames * kFrames;  // 3·32² per frame: 5 frames per pass, then 1
  const at::Tensor x = at::randn({n, c.in_channels, 32, 32}), t = at::randint(0, 1000, {n}, at::kLong);
  const at::Tensor ctx = at::randn({n, 77, c.context_dim}), cam = at::randn({n, c.camera_dim});
  std::vector<at::Tensor> features;
  const at::Tensor eps = unet().forward_features(x, t, ctx, cam, kFrames, {0, 2}, features);
  ASSERT_EQ(eps.size(0), n);
  ASSERT_EQ(features.size(), 2u);
  for (int64_t f : {0, 4, 5}) {
    auto part = [&](const at::Tensor& v) { return v.narrow(0, f * kFrames, kFrames); };
    std::vector<at::Tensor> alone_features;
    const at::Tensor alone = unet().forward_features(part(x), part(t), part(ctx), part(cam), kFrames, {0, 2}, alone_features);
    EXPECT_LT(max_error_relative_to_peak(part(eps), alone), 2e-5) << "frame " << f;
    for (size_t i = 0; i < 2; ++i)
      EXPECT_LT(max_error_relative_to_peak(part(features[i]), alone_features[i]), 2e-5) << "frame " << f << " feature " << i;
  }
}

TEST_F(Tiny2, ViewsInteractOnlyThroughMultiViewAttention) {
  const Batch b = batch(kFrames, 3);
  const at::Tensor grouped = unet().forward(b.x, b.t, b.ctx, b.cam, kFrames);
  const at::Tensor single = unet().forward(b.x, b.t, b.ctx, b.cam, 1);
  EXPECT_FALSE(at::allclose(grouped, single, 1e-3, 1e-3));  // the views see each other
  // Changing view 2 changes views 0 and 1 only when they share a group.
  at::Tensor x2 = b.x.clone();
  x2[2].add_(1.0);
  EXPECT_FALSE(at::allclose(unet().forward(x2, b.t, b.ctx, b.cam, kFrames)[0], grouped[0], 1e-4, 1e-4));
  EXPECT_TRUE(at::allclose(unet().forward(x2, b.t, b.ctx, b.cam, 1)[0], single[0], 1e-5, 1e-6));
  // The camera embedding is live.
  EXPECT_FALSE(at::allclose(unet().forward(b.x, b.t, b.ctx, b.cam + 0.5, kFrames), grouped, 1e-4, 1e-4));
}

TEST_F(Tiny2, QueryChunkingDoesNotChangeTheResult) {
  const Batch b = batch(kFrames, 4);
  const at::Tensor whole = unet().forward(b.x, b.t, b.ctx, b.cam, kFrames);
  MultiViewUNet& u = model_->unet();
  const AttentionOptions saved = u.attention_options();
  AttentionOptions chunked;
  chunked.query_chunk = 7;  // not a divisor of any sequence length
  u.set_attention_options(chunked);
  const at::Tensor pieces = u.forward(b.x, b.t, b.ctx, b.cam, kFrames);
  AttentionOptions tiny_budget;
  tiny_budget.budget_bytes = 4096;  // forces one query row per chunk
  u.set_attention_options(tiny_budget);
  const at::Tensor rows = u.forward(b.x, b.t, b.ctx, b.cam, kFrames);
  u.set_attention_options(saved);
  EXPECT_TRUE(at::allclose(pieces, whole, 1e-4, 1e-5));
  EXPECT_TRUE(at::allclose(rows, whole, 1e-4, 1e-5));
  EXPECT_EQ(choose_query_chunk(40, 4096, 4096, int64_t{256} << 20), 204);
  EXPECT_EQ(choose_query_chunk(4, 10, 10, int64_t{1} << 30), 10);
  EXPECT_EQ(choose_query_chunk(4, 10, 10, 1), 1);
}

TEST_F(Tiny2, SelfAttentionHookSeesEveryLayerAndCanRewire) {
  const Batch b = batch(2 * kFrames, 5);
  const at::Tensor plain = unet().forward(b.x, b.t, b.ctx, b.cam, kFrames);
  std::vector<SelfAttentionSite> sites;
  const SelfAttentionHook identity = [&](const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                         const SelfAttentionSite& s) {
    sites.push_back(s);
    EXPECT_EQ(q.size(0), 2 * s.heads);                    // G·heads
    EXPECT_EQ(q.size(1), s.num_frames * s.tokens_per_view);  // all views of the group
    EXPECT_EQ(q.size(2), 8);                              // head dim
    return attention(q, k, v, 1.0 / std::sqrt(8.0), s.query_chunk);
  };
  EXPECT_TRUE(at::allclose(unet().forward(b.x, b.t, b.ctx, b.cam, kFrames, identity), plain, 1e-5, 1e-6));
  ASSERT_EQ(static_cast<int>(sites.size()), unet().num_self_attention_layers());
  // tiny2: attention at ds 1 (levels 0) and ds 4 (level 2, and the middle), depth 2.
  EXPECT_EQ(unet().num_self_attention_layers(), 2 * (1 + 1 + 1 + 2 + 2));
  for (size_t i = 0; i < sites.size(); ++i) EXPECT_EQ(sites[i].layer, static_cast<int>(i));
  EXPECT_EQ(sites.front().tokens_per_view, 64);
  EXPECT_EQ(sites.front().heads, 4);
  EXPECT_EQ(sites[2].tokens_per_view, 4);  // first ds-4 site: 2x2 per view
  EXPECT_EQ(sites[2].heads, 8);
  // Rewiring: group 1 attends to group 0's keys and values (the RSActrl pattern) changes only group 1.
  const SelfAttentionHook share = [](const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                     const SelfAttentionSite& s) {
    const int64_t h = s.heads;
    at::Tensor k2 = k.clone(), v2 = v.clone();
    k2.narrow(0, h, h).copy_(k.narrow(0, 0, h));
    v2.narrow(0, h, h).copy_(v.narrow(0, 0, h));
    return attention(q, k2, v2, 1.0 / std::sqrt(8.0), s.query_chunk);
  };
  const at::Tensor shared = unet().forward(b.x, b.t, b.ctx, b.cam, kFrames, share);
  EXPECT_TRUE(at::allclose(shared.narrow(0, 0, kFrames), plain.narrow(0, 0, kFrames), 1e-5, 1e-6));
  EXPECT_FALSE(at::allclose(shared.narrow(0, kFrames, kFrames), plain.narrow(0, kFrames, kFrames), 1e-3, 1e-3));
  const SelfAttentionHook wrong = [](const at::Tensor& q, const at::Tensor&, const at::Tensor&,
                                     const SelfAttentionSite&) { return q.narrow(1, 0, 1); };
  EXPECT_THROW(unet().forward(b.x, b.t, b.ctx, b.cam, kFrames, wrong), Error);
}

TEST_F(Tiny2, CancellationStopsTheForward) {
  const Batch b = batch(kFrames, 6);
  CancellationToken token;
  token.cancel();
  a3d::test::expect_error(ErrorCode::kCancelled, "",
                     [&] { unet().forward(b.x, b.t, b.ctx, b.cam, kFrames, nullptr, &token); });
}

TEST_F(Tiny2, BadUNetInputsAreInvalidArguments) {
  const Batch b = batch(kFrames, 7);
  auto expect_invalid = [](auto&& f) { a3d::test::expect_invalid_argument("", f); };
  expect_invalid([&] { unet().forward(b.x, b.t, b.ctx, b.cam, 2); });                       // 3 % 2
  expect_invalid([&] { unet().forward(b.x, b.t, b.ctx.narrow(2, 0, 10), b.cam, kFrames); });  // context dim
  expect_invalid([&] { unet().forward(b.x, b.t.narrow(0, 0, 2), b.ctx, b.cam, kFrames); });   // timesteps
  expect_invalid([&] { unet().forward(b.x, b.t, b.ctx, b.cam.narrow(1, 0, 4), kFrames); });   // camera dim
  expect_invalid([&] { unet().forward(b.x.narrow(2, 0, 6), b.t, b.ctx, b.cam, kFrames); });   // 6 % 4
  at::Tensor nan = b.x.clone();
  nan[0][0][0][0] = std::numeric_limits<float>::quiet_NaN();
  expect_invalid([&] { unet().forward(nan, b.t, b.ctx, b.cam, kFrames); });
}

TEST_F(Tiny2, VaeShapesAndPerImageIndependence) {
  at::manual_seed(8);
  const at::Tensor image = at::rand({2, 3, 32, 32}) * 2 - 1;
  const VaePosterior post = model_->vae().encode(image);
  EXPECT_EQ(post.moments.sizes(), (at::IntArrayRef{2, 8, 16, 16}));
  EXPECT_EQ(post.mean.sizes(), (at::IntArrayRef{2, 4, 16, 16}));
  EXPECT_TRUE(at::allclose(model_->vae().encode(image.narrow(0, 1, 1)).mean, post.mean.narrow(0, 1, 1), 1e-4, 1e-5));
  EXPECT_TRUE(at::allclose(post.std, at::exp(0.5 * post.logvar)));
  const at::Tensor decoded = model_->decode_latents(post.mean * 0.18215);
  EXPECT_EQ(decoded.sizes(), image.sizes());
  EXPECT_TRUE(at::allclose(model_->vae().decode(post.mean.narrow(0, 0, 1)), decoded.narrow(0, 0, 1), 1e-4, 1e-5));
  EXPECT_THROW(model_->vae().encode(at::rand({1, 3, 31, 32})), Error);
  EXPECT_THROW(model_->vae().decode(at::rand({1, 3, 16, 16})), Error);
}

TEST_F(Tiny2, VaeResultsDoNotDependOnImagesPerPass) {
  at::manual_seed(9);
  const at::Tensor image = at::rand({5, 3, 32, 32}) * 2 - 1;
  const AutoencoderKL& vae = model_->vae();
  const at::Tensor whole = vae.encode(image, 5).moments;
  const at::Tensor latents = vae.encode(image, 5).mean;
  const at::Tensor decoded = vae.decode(latents, 5);
  // Other batch sizes let oneDNN sum in another order: ~5e-6 apart on values up to ~3.
  for (int64_t group : {1, 2, 3}) {
    EXPECT_TRUE(at::allclose(vae.encode(image, group).moments, whole, 1e-5, 1e-5)) << group << " per pass";
    EXPECT_TRUE(at::allclose(vae.decode(latents, group), decoded, 1e-5, 1e-5)) << group << " per pass";
  }
  // The automatic grouping (all five at this size) gives the same, too.
  EXPECT_TRUE(at::allclose(vae.decode(latents), decoded, 1e-5, 1e-5));
}

TEST_F(Tiny2, TextTowerIsCausal) {
  at::Tensor tokens = at::randint(0, 49408, {2, 77}, at::kLong);
  const at::Tensor out = model_->text().encode(tokens);
  EXPECT_EQ(out.sizes(), (at::IntArrayRef{2, 77, 48}));
  at::Tensor changed = tokens.clone();
  changed[0][40] = (changed[0][40].item<int64_t>() + 1) % 49408;
  const at::Tensor out2 = model_->text().encode(changed);
  EXPECT_TRUE(at::allclose(out2[0].narrow(0, 0, 40), out[0].narrow(0, 0, 40), 1e-5, 1e-6));
  EXPECT_FALSE(at::allclose(out2[0].narrow(0, 40, 37), out[0].narrow(0, 40, 37), 1e-4, 1e-4));
  EXPECT_TRUE(at::allclose(out2[1], out[1]));
  at::Tensor bad = tokens.clone();
  bad[1][3] = 49408;
  EXPECT_THROW(model_->text().encode(bad), Error);
  EXPECT_THROW(model_->text().encode(tokens.narrow(1, 0, 76)), Error);
}

TEST_F(Tiny2, InitWeightsDirectoryLoadsStrictlyAndMatchesTheInMemoryModel) {
  const std::string dir = a3d::test::temp_dir("tiny2");
  const size_t keys = write_random_model(named_model_config("tiny2"), 7, dir,
                                         a3d::test::shared_path("goldens/tiny/bpe_simple_vocab_16e6.txt.gz"));
  const MvDreamModel loaded = MvDreamModel::load(dir);
  const auto file = SafetensorsFile::open(dir + "/weights.safetensors");
  EXPECT_EQ(file.names().size(), keys);
  EXPECT_TRUE(file.contains("cond_stage_model.model.transformer.resblocks.1.ln_1.weight"));
  EXPECT_TRUE(file.contains("cond_stage_model.model.logit_scale"));
  EXPECT_TRUE(file.contains("posterior_mean_coef2"));
  EXPECT_EQ(loaded.config().unet.channel_mult, (std::vector<int64_t>{1, 3, 2}));
  const Batch b = batch(kFrames, 9);
  EXPECT_TRUE(at::equal(loaded.unet().forward(b.x, b.t, b.ctx, b.cam, kFrames),
                        unet().forward(b.x, b.t, b.ctx, b.cam, kFrames)));
  EXPECT_EQ(loaded.encode_prompts({"a dog", ""}).sizes(), (at::IntArrayRef{2, 77, 48}));
}

}  // namespace
}  // namespace a3d::diffusion
