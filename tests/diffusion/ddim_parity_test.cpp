#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/ddim.h"
#include "diffusion/model.h"
#include "diffusion/unet.h"
#include "parity.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

using test::close_to_golden;
using test::golden;
using test::Tolerance;

const Tolerance kTable{1e-6, 1e-6, -1};
const Tolerance kTemb{1e-5, 1e-5, -1};

at::Tensor as_tensor(const std::vector<float>& v) { return at::tensor(v, at::kFloat); }
at::Tensor as_tensor(const std::vector<int64_t>& v) { return at::tensor(v, at::kLong); }

TEST(Schedule, MatchesReferenceTables) {
  const auto g = golden("common/schedule");
  const NoiseSchedule s = NoiseSchedule::make(ScheduleConfig{});
  EXPECT_TRUE(close_to_golden(s.betas_f64, g.tensor("betas_f64"), {1e-12, 1e-12, -1}));
  EXPECT_TRUE(close_to_golden(s.alphas_cumprod_f64, g.tensor("alphas_cumprod_f64"), {1e-12, 1e-12, -1}));
  EXPECT_TRUE(close_to_golden(s.alphas_cumprod, g.tensor("alphas_cumprod"), kTable));
  for (const auto& [name, t] : schedule_buffers(s)) {
    if (!g.contains(name)) continue;
    SCOPED_TRACE(name);
    EXPECT_TRUE(close_to_golden(t, g.tensor(name), kTable));
  }
  // Spot values of the reference schedule (docs/diffusion.md, "Noise schedule and DDIM").
  EXPECT_NEAR(s.alphas_cumprod[0].item<float>(), 0.99915f, 1e-6);
  EXPECT_NEAR(s.alphas_cumprod[500].item<float>(), 0.2763326838f, 1e-6);
  EXPECT_NEAR(s.alphas_cumprod[999].item<float>(), 0.0046600985f, 1e-6);
}

TEST(Schedule, DdimTablesMatchReference) {
  const auto g = golden("common/schedule");
  const NoiseSchedule s = NoiseSchedule::make(ScheduleConfig{});
  for (int steps : {10, 20, 50}) {
    SCOPED_TRACE(steps);
    const DdimSchedule d = DdimSchedule::make(s, steps);
    const std::string p = "ddim" + std::to_string(steps) + "_";
    EXPECT_TRUE(at::equal(as_tensor(d.timesteps), g.tensor(p + "timesteps")));
    EXPECT_TRUE(close_to_golden(as_tensor(d.alphas), g.tensor(p + "alphas"), kTable));
    EXPECT_TRUE(close_to_golden(as_tensor(d.alphas_prev), g.tensor(p + "alphas_prev"), kTable));
    EXPECT_TRUE(close_to_golden(as_tensor(d.sqrt_one_minus_alphas), g.tensor(p + "sqrt_one_minus_alphas"), kTable));
  }
  // S = 30 does not divide 1000: the reference keeps 31 entries.
  EXPECT_EQ(DdimSchedule::make(s, 30).size(), 31u);
  EXPECT_THROW(DdimSchedule::make(s, 0), Error);
  // The reference would index ā at t = 1000 and fail; the one definition of τ drops that entry.
  const DdimSchedule all = DdimSchedule::make(s, 1000);
  EXPECT_EQ(all.size(), 999u);
  EXPECT_EQ(all.timesteps.back(), 999);
  EXPECT_THROW(DdimSchedule::make(s, 1001), Error);
}

TEST(Schedule, TimestepEmbeddingsMatchReference) {
  const auto g = golden("common/schedule");
  const at::Tensor t = g.tensor("temb_timesteps");
  EXPECT_TRUE(close_to_golden(timestep_embedding(t, 32), g.tensor("temb_32"), kTemb));
  EXPECT_TRUE(close_to_golden(timestep_embedding(t, 320), g.tensor("temb_320"), kTemb));
  const at::Tensor one = timestep_embedding(at::tensor({int64_t{1}}), 320);
  EXPECT_NEAR(one[0][0].item<float>(), 0.5403023f, 1e-6);
  EXPECT_NEAR(one[0][160].item<float>(), 0.8414710f, 1e-6);
}

class DdimParity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ModelParts parts;
    parts.text = false;
    parts.tokenizer = false;
    model_ = new MvDreamModel(MvDreamModel::load(test::tiny_dir(), parts));
  }
  static void TearDownTestSuite() {
    delete model_;
    model_ = nullptr;
  }
  static MvDreamModel* model_;
};
MvDreamModel* DdimParity::model_ = nullptr;

TEST_F(DdimParity, CfgSamplingMatchesReference) {
  const auto g = golden("tiny/ddim_cfg");
  const int64_t frames = g.tensor("num_frames").item<int64_t>();
  Conditioning cond{g.tensor("cond_context"), g.tensor("camera"), frames};
  Conditioning uncond{g.tensor("uncond_context"), g.tensor("camera"), frames};
  DdimOptions opt;
  opt.steps = 10;
  opt.guidance = 7.5;
  opt.record_trajectory = true;
  int events = 0;
  opt.progress = [&](const ProgressEvent& e) {
    ++events;
    EXPECT_EQ(e.total, 10);
  };
  const DdimTrajectory r = ddim_sample(model_->unet(), model_->schedule(), g.tensor("x_T"), cond, uncond, opt);
  EXPECT_EQ(events, 10);
  EXPECT_TRUE(at::equal(as_tensor(r.timesteps), g.tensor("timesteps")));
  const DdimSchedule d = DdimSchedule::make(model_->schedule(), 10);
  EXPECT_TRUE(close_to_golden(as_tensor(d.alphas), g.tensor("ddim_alphas"), kTable));
  EXPECT_TRUE(close_to_golden(as_tensor(d.alphas_prev), g.tensor("ddim_alphas_prev"), kTable));
  EXPECT_TRUE(close_to_golden(as_tensor(d.sqrt_one_minus_alphas), g.tensor("ddim_sqrt_one_minus_alphas"), kTable));
  const Tolerance latent{2e-3, 1e-4, 5e-5}, model_out{2e-4, 1e-4, 5e-5};
  EXPECT_TRUE(close_to_golden(r.model_out_steps, g.tensor("model_out_steps"), model_out));
  EXPECT_TRUE(close_to_golden(r.x_steps, g.tensor("x_steps"), latent));
  EXPECT_TRUE(close_to_golden(r.pred_x0_steps, g.tensor("pred_x0_steps"), latent));
  EXPECT_TRUE(close_to_golden(r.result, g.tensor("samples"), latent));

  const at::Tensor image = model_->decode_latents(r.result);
  EXPECT_TRUE(close_to_golden(image, g.tensor("image"), model_out));
  const at::Tensor u8 = to_uint8_nhwc(image), ref = g.tensor("image_u8");
  ASSERT_EQ(u8.sizes(), ref.sizes());
  const at::Tensor diff = (u8.to(at::kInt) - ref.to(at::kInt)).abs();
  EXPECT_LE(diff.max().item<int>(), 1);
  EXPECT_GE(diff.eq(0).to(at::kDouble).mean().item<double>(), 0.999);
}

TEST_F(DdimParity, InversionMatchesReference) {
  const auto g = golden("tiny/ddim_inversion");
  Conditioning cond{g.tensor("cond_context"), g.tensor("camera"), g.tensor("num_frames").item<int64_t>()};
  DdimOptions opt;
  opt.steps = 10;
  opt.guidance = 1.0;
  opt.record_trajectory = true;
  const DdimTrajectory inv = ddim_invert(model_->unet(), model_->schedule(), g.tensor("x0"), cond, std::nullopt, opt);
  const Tolerance tol{2e-3, 2e-4, 1e-4};
  EXPECT_TRUE(at::equal(as_tensor(inv.timesteps), g.tensor("timesteps")));
  EXPECT_TRUE(close_to_golden(inv.eps_steps, g.tensor("eps_steps"), tol));
  EXPECT_TRUE(close_to_golden(inv.x_steps, g.tensor("x_steps"), tol));
  EXPECT_TRUE(close_to_golden(inv.result, g.tensor("x_T"), tol));
  const DdimTrajectory recon = ddim_sample(model_->unet(), model_->schedule(), inv.result, cond, std::nullopt, opt);
  EXPECT_TRUE(close_to_golden(recon.result, g.tensor("recon"), tol));
}

TEST_F(DdimParity, InversionIsTheInverseOfSamplingForAFixedEps) {
  // With the same eps in both directions the two updates are exact inverses (docs/diffusion.md,
  // "DDIM inversion"): a hook-free check on the equations, independent of the UNet.
  const NoiseSchedule& s = model_->schedule();
  const DdimSchedule d = DdimSchedule::make(s, 10);
  const at::Tensor x = at::randn({2, 4, 4, 4}), e = at::randn({2, 4, 4, 4});
  for (size_t k = 0; k < d.size(); ++k) {
    const float a = d.alphas[k], ap = d.alphas_prev[k];
    const at::Tensor up = ((x - e * std::sqrt(1 - ap)) / std::sqrt(ap)) * std::sqrt(a) + e * std::sqrt(1 - a);
    const at::Tensor back = ((up - e * d.sqrt_one_minus_alphas[k]) / std::sqrt(a)) * std::sqrt(ap) + e * std::sqrt(1 - ap);
    EXPECT_TRUE(at::allclose(back, x, 1e-4, 1e-4));
  }
}

TEST_F(DdimParity, RejectsBadConditioning) {
  const at::Tensor x = at::randn({4, 4, 16, 16});
  Conditioning cond{at::randn({4, 77, 64}), at::randn({4, 16}), 4};
  DdimOptions opt;
  opt.steps = 2;
  opt.guidance = 7.5;
  EXPECT_THROW(ddim_sample(model_->unet(), model_->schedule(), x, cond, std::nullopt, opt), Error);
  Conditioning bad{at::randn({3, 77, 64}), std::nullopt, 4};
  opt.guidance = 1.0;
  EXPECT_THROW(ddim_sample(model_->unet(), model_->schedule(), x, bad, std::nullopt, opt), Error);
  CancellationToken token;
  token.cancel();
  opt.cancel = &token;
  a3d::test::expect_error(ErrorCode::kCancelled, "",
                     [&] { ddim_sample(model_->unet(), model_->schedule(), x, cond, std::nullopt, opt); });
}

}  // namespace
}  // namespace a3d::diffusion
