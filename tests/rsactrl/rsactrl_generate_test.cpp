// The generation driver on the tiny random model (goldens/tiny): the real UNet, VAE and text
// encoder code paths with the RSActrl frame layout, 2 views, 10 DDIM steps.
#include <cmath>
#include <memory>
#include <vector>

#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/rsactrl.h"
#include "diffusion/safetensors.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

constexpr int kViews = 2;
constexpr int kSteps = 10;

class RsactrlGenerate : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // One intra-op thread: the bitwise determinism below is for a fixed thread count, and it keeps
    // the suite cheap on a shared 2-core CI machine.
    at::set_num_threads(1);
    model_ = std::make_unique<MvDreamModel>(MvDreamModel::load(test::shared_path("goldens/tiny")));
  }
  static void TearDownTestSuite() { model_.reset(); }

  static RsactrlInputs inputs(const std::string& source, const std::string& target) {
    at::manual_seed(1234);
    RsactrlInputs in;
    // Smooth random images in (−1, 1), the size the tiny VAE takes (128 px).
    in.images = at::tanh(at::upsample_bilinear2d(at::randn({kViews, 3, 8, 8}) * 1.5, {128, 128},
                                                 false));
    // The reference's get_camera(4, 15, 0) rows for azimuths 0° and 180°.
    const SafetensorsFile cams =
        SafetensorsFile::open(test::shared_path("goldens/common/camera.safetensors"));
    in.cameras = cams.tensor("cam_f4_e15_a0").index({at::indexing::Slice(0, 4, 2)}).clone();
    const at::Tensor ctx = model_->encode_prompts({source, target, ""});
    in.source_context = ctx.narrow(0, 0, 1);
    in.target_context = ctx.narrow(0, 1, 1);
    in.negative_context = ctx.narrow(0, 2, 1);
    return in;
  }

  static RsactrlOptions options() {
    RsactrlOptions o;
    o.steps = kSteps;
    o.depth = 7;
    return o;
  }

  static std::unique_ptr<MvDreamModel> model_;
};
std::unique_ptr<MvDreamModel> RsactrlGenerate::model_;

double max_abs(const at::Tensor& a, const at::Tensor& b) { return (a - b).abs().max().item<double>(); }

TEST_F(RsactrlGenerate, SamePromptKeepsArticulationFramesEqualToSourceFrames) {
  // Target prompt = source prompt, anchoring off (anchoring moves only the source frames, so it
  // separates them by design). Both frames of a view start from the same inverted latent, so they
  // stay equal through every step only if the whole frame layout is right: per-frame text contexts
  // and duplicated cameras (AABB…), the uncond/cond halves, and a rewired attention in which A_v =
  // S_v makes every articulated view's key set equal its source view's (docs/rsactrl.md, "Rewired
  // self-attention").
  const RsactrlInputs in = inputs("a tiger standing still, 3d asset", "a tiger standing still, 3d asset");
  const RsactrlModel model = rsactrl_model(*model_);
  RsactrlOptions o = options();
  o.anchor_weight = 1.0;
  const at::Tensor z = encode_views(model, in.images);
  const InversionResult inv =
      invert(model, z, in.cameras, in.source_context, in.negative_context, o);
  ASSERT_EQ(inv.trajectory.size(), static_cast<size_t>(kSteps + 1));
  const ArticulationResult art =
      articulate(model, inv, in.cameras, in.target_context, in.negative_context, o, o.depth, true);
  ASSERT_EQ(art.target_x.size(), static_cast<size_t>(kSteps + 1));
  // Float tolerance relative to the latents' range (random weights at guidance 10 grow them).
  const double tolerance = 1e-5 * std::max(1.0, art.source_x.back().abs().max().item<double>());
  for (size_t t = 0; t < art.target_x.size(); ++t)
    EXPECT_LT(max_abs(art.target_x[t], art.source_x[t]), tolerance) << "step " << t;
  // Control: with anchoring on, the same run separates the frames far beyond that tolerance.
  o.anchor_weight = 0.5;
  const ArticulationResult anchored =
      articulate(model, inv, in.cameras, in.target_context, in.negative_context, o, o.depth, true);
  EXPECT_GT(max_abs(anchored.target_x.back(), anchored.source_x.back()), 100 * tolerance);
}

TEST_F(RsactrlGenerate, GuidanceOneRoundTripErrorIsExactlyTheAccumulatedNoiseMismatch) {
  // Standard-mode inversion (x_i at ā(τ_i)), then un-shifted sampling from depth 1 (T[K−1], the
  // deepest latent at a sampler level) back to level τ_0, guidance 1, same prompt, no anchoring.
  // Sampling step i + 1 is the exact inverse of inversion step i except that it evaluates
  // ε' = ε(y_{i+1}, τ_{i+1}) where the inversion used ε = ε(x_i, τ_i). With
  // x_{i+1} = r_i·x_i + c_i·ε_i that gives e_i = (e_{i+1} − c_i·Δ_i)/r_i for e = y − x,
  // Δ_i = ε'_{i+1} − ε_i, e_{K−1} = 0, hence the bound ‖e_0‖ ≤ Σ_i |c_i|/(r_0…r_i)·‖Δ_i‖.
  // A real denoiser keeps Δ small; these random weights do not (ε of a random UNet is not smooth
  // in t), so the test checks the identity and the bound rather than a small absolute error.
  const RsactrlInputs in = inputs("a tiger standing still, 3d asset", "a tiger standing still, 3d asset");
  const RsactrlModel model = rsactrl_model(*model_);
  const at::Tensor z = encode_views(model, in.images);
  RsactrlOptions o = options();
  o.inversion_mode = InversionMode::kStandard;
  o.time_shift = false;
  o.anchor_weight = 1.0;
  o.guidance = o.inversion_guidance = 1.0;
  const InversionResult inv = invert(model, z, in.cameras, in.source_context, in.negative_context, o);
  const ArticulationResult art =
      articulate(model, inv, in.cameras, in.target_context, in.negative_context, o, 1, true);
  ASSERT_EQ(art.source_x.size(), static_cast<size_t>(kSteps + 1));  // start + K steps (j = K−1 … 0)
  const auto steps = inversion_steps(model.alphas_cumprod, uniform_ddim_timesteps(1000, kSteps),
                                     InversionMode::kStandard);
  // y_i = source_x[K−1−i]; ε'_{i+1} = source_eps[K−2−i].
  const at::Tensor measured = art.source_x[kSteps - 1] - inv.trajectory[0];
  at::Tensor predicted = at::zeros_like(measured);
  double bound = 0;
  std::vector<double> amplification(kSteps - 1);
  double r_product = 1;
  for (int i = 0; i < kSteps - 1; ++i) {
    r_product *= std::sqrt(steps[i].b / steps[i].a);
    amplification[i] = r_product;
  }
  for (int i = kSteps - 2; i >= 0; --i) {
    const double r = std::sqrt(steps[i].b / steps[i].a);
    const double c = std::sqrt(1 - steps[i].b) - r * std::sqrt(1 - steps[i].a);
    const at::Tensor delta = art.source_eps[kSteps - 2 - i] - inv.eps[i];
    predicted = (predicted - c * delta) / r;
    bound += std::abs(c) / amplification[i] * delta.norm().item<double>();
  }
  const double err = measured.norm().item<double>(), rel = err / z.norm().item<double>();
  std::printf("guidance-1 round trip: ‖y0 − x0‖/‖x0‖ = %.4g, bound Σ|c|/Πr·‖Δ‖ = %.4g (relative %.4g)\n",
              rel, bound, bound / z.norm().item<double>());
  EXPECT_LT((predicted - measured).norm().item<double>(), 1e-4 * err);
  EXPECT_LE(err, bound * (1 + 1e-6));
}

TEST_F(RsactrlGenerate, GenerationIsBitwiseDeterministicAndReportsCompleteOrderedProgress) {
  const RsactrlInputs in = inputs("a tiger standing still, 3d asset", "a tiger running, 3d asset");
  const RsactrlModel model = rsactrl_model(*model_);
  std::vector<ProgressEvent> events;
  std::vector<Preview> previews;
  RsactrlCallbacks cb;
  cb.progress = [&](const ProgressEvent& e) { events.push_back(e); };
  cb.preview = [&](const Preview& p) { previews.push_back(p); };
  RsactrlOptions o = options();
  o.preview_every = 4;
  const RsactrlResult a = generate(model, in, o, cb);
  const RsactrlResult b = generate(model, in, o);
  ASSERT_TRUE(a.targets.defined());
  EXPECT_EQ(a.targets.sizes(), (std::vector<int64_t>{kViews, 3, 128, 128}));
  EXPECT_TRUE(at::equal(a.targets, b.targets));
  EXPECT_TRUE(at::equal(a.sources, b.sources));
  EXPECT_TRUE(at::equal(a.target_latents, b.target_latents));
  EXPECT_GT(max_abs(a.targets, a.sources), 1e-3);

  ASSERT_EQ(events.size(), static_cast<size_t>(2 * kSteps));
  double last_elapsed = 0;
  for (int i = 0; i < 2 * kSteps; ++i) {
    const ProgressEvent& e = events[i];
    EXPECT_EQ(e.stage, "rsactrl");
    EXPECT_EQ(e.phase, i < kSteps ? "inversion" : "articulation");
    EXPECT_EQ(e.step, i % kSteps + 1);
    EXPECT_EQ(e.total, kSteps);
    EXPECT_GE(e.elapsed_s, last_elapsed);
    last_elapsed = e.elapsed_s;
    EXPECT_EQ(e.metrics.at("unet_evals"), i + 1);
    // Inversion runs the V source frames under CFG (2V images), articulation both frames (4V).
    const double images = i < kSteps ? 2.0 * kViews * (i + 1) : 2.0 * kViews * kSteps + 4.0 * kViews * (i + 1 - kSteps);
    EXPECT_EQ(e.metrics.at("unet_images"), images);
    EXPECT_GE(e.eta_s, 0.0);
  }
  EXPECT_EQ(events.back().eta_s, 0.0);
  EXPECT_EQ(a.diagnostics.unet_calls, 2 * kSteps);
  EXPECT_EQ(a.diagnostics.inversion_noise_difference.size(), static_cast<size_t>(kSteps));
  EXPECT_EQ(a.diagnostics.articulation_noise_difference.size(), static_cast<size_t>(kSteps));
  EXPECT_EQ(a.diagnostics.depth, 7);
  ASSERT_EQ(previews.size(), 2u);  // after steps 4 and 8
  EXPECT_EQ(previews[0].step, 4);
  EXPECT_EQ(previews[1].step, 8);
  EXPECT_EQ(previews[0].images.sizes(), a.targets.sizes());
}

TEST_F(RsactrlGenerate, CancellationStopsWithinOneStep) {
  const RsactrlInputs in = inputs("a tiger standing still, 3d asset", "a tiger running, 3d asset");
  const RsactrlModel model = rsactrl_model(*model_);
  for (int cancel_at : {3, kSteps + 2}) {  // once in the inversion, once in the articulation
    RsactrlCallbacks cb;
    int events = 0, after_cancel = 0;
    cb.progress = [&](const ProgressEvent&) {
      ++events;
      if (events > cancel_at) ++after_cancel;
      if (events == cancel_at) cb.cancel.cancel();
    };
    a3d::test::expect_error(ErrorCode::kCancelled, "", [&] { generate(model, in, options(), cb); });
    EXPECT_EQ(events, cancel_at);
    EXPECT_EQ(after_cancel, 0);
  }
}

TEST_F(RsactrlGenerate, NoiseDifferenceDepthCostsNoExtraUnetWork) {
  const RsactrlInputs in = inputs("a tiger standing still, 3d asset", "a tiger running, 3d asset");
  const RsactrlModel model = rsactrl_model(*model_);
  RsactrlOptions o = options();
  o.depth_mode = DepthMode::kNoiseDifference;
  o.depth_rule = {1, kSteps - 1};
  const RsactrlResult r = generate(model, in, o);
  const auto& d = r.diagnostics;
  ASSERT_EQ(d.inversion_noise_difference_rms.size(), static_cast<size_t>(kSteps));
  EXPECT_EQ(d.depth, choose_depth(d.inversion_noise_difference_rms, o.depth_rule).depth);
  EXPECT_EQ(d.noise_rule.depth, d.depth);
  EXPECT_EQ(d.unet_images, int64_t{kSteps} * (2 * kViews + 4 * kViews));
  for (size_t k = 0; k < d.inversion_noise_difference.size(); ++k)
    EXPECT_NEAR(d.inversion_noise_difference[k],
                d.inversion_noise_difference_rms[k] * std::sqrt(2.0 * kViews * 4 * 16 * 16), 1e-6 * d.inversion_noise_difference[k]);
}

TEST_F(RsactrlGenerate, DepthSearchScoresEveryCandidateAndRunsOnceMore) {
  const RsactrlInputs in = inputs("a tiger standing still, 3d asset", "a tiger running, 3d asset");
  const RsactrlModel model = rsactrl_model(*model_);
  RsactrlOptions o = options();
  o.depth_mode = DepthMode::kSearch;
  o.search_depths = {3, 6};
  o.search_space = SearchSpace::kLatent;
  const RsactrlResult r = generate(model, in, o);
  const auto& d = r.diagnostics;
  ASSERT_EQ(d.search_scores.size(), 2u);
  EXPECT_EQ(d.depth, pick_searched_depth(d.search_scores));
  EXPECT_EQ(d.unet_images, int64_t{kSteps} * 2 * kViews + 3 * int64_t{kSteps} * 4 * kViews);
}

TEST_F(RsactrlGenerate, BadInputsAreRejected) {
  const RsactrlModel model = rsactrl_model(*model_);
  RsactrlInputs in = inputs("a", "b");
  RsactrlOptions o = options();
  o.depth = kSteps + 1;
  EXPECT_THROW(generate(model, in, o), Error);
  o = options();
  o.anchor_weight = 1.5;
  EXPECT_THROW(generate(model, in, o), Error);
  RsactrlInputs bad = in;
  bad.cameras = in.cameras.narrow(0, 0, 1);
  a3d::test::expect_invalid_argument("cameras", [&] { generate(model, bad, options()); });
  bad = in;
  bad.target_context = at::zeros({1, 77, 3});
  EXPECT_THROW(generate(model, bad, options()), Error);
  bad = in;
  bad.images = in.images.clone();
  bad.images[0][0][0][0] = NAN;
  EXPECT_THROW(generate(model, bad, options()), Error);
}

}  // namespace
}  // namespace a3d::diffusion
