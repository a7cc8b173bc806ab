// Inversion coefficient pairs and the (depth → start noise level) table (docs/rsactrl.md,
// "Inversion" and "Depth and time shift"), from the reference's own ā table
// (goldens/common/schedule.safetensors).
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/ddim.h"
#include "diffusion/rsactrl.h"
#include "diffusion/rsactrl_schedule.h"
#include "diffusion/safetensors.h"
#include "support/test_support.h"

namespace a3d::diffusion {
namespace {

struct ReferenceSchedule {
  std::vector<double> alphas_cumprod;
  std::vector<int64_t> timesteps;
};

ReferenceSchedule reference_schedule() {
  const SafetensorsFile file =
      SafetensorsFile::open(a3d::test::shared_path("goldens/common/schedule.safetensors"));
  ReferenceSchedule s;
  const at::Tensor ac = file.tensor("alphas_cumprod", at::kDouble).contiguous();
  s.alphas_cumprod.assign(ac.data_ptr<double>(), ac.data_ptr<double>() + ac.numel());
  const at::Tensor tau = file.tensor("ddim50_timesteps", at::kLong).contiguous();
  s.timesteps.assign(tau.data_ptr<int64_t>(), tau.data_ptr<int64_t>() + tau.numel());
  return s;
}

TEST(RsactrlSchedule, TablesMatchTheReferenceBuffers) {
  const ReferenceSchedule s = reference_schedule();
  const at::Tensor table = NoiseSchedule::make(ScheduleConfig{}).alphas_cumprod.to(at::kDouble).contiguous();
  const std::vector<double> ac(table.data_ptr<double>(), table.data_ptr<double>() + table.numel());
  ASSERT_EQ(ac.size(), s.alphas_cumprod.size());
  for (size_t t = 0; t < ac.size(); ++t) EXPECT_NEAR(ac[t], s.alphas_cumprod[t], 1e-6) << t;
  EXPECT_EQ(uniform_ddim_timesteps(1000, 50), s.timesteps);
  EXPECT_EQ(uniform_ddim_timesteps(1000, 30).size(), 31u);  // the reference's overshoot, kept
  EXPECT_THROW(uniform_ddim_timesteps(1000, 0), Error);
  EXPECT_EQ(uniform_ddim_timesteps(1000, 3), (std::vector<int64_t>{1, 334, 667}));  // τ = 1000 dropped
  EXPECT_EQ(DdimSchedule::make(NoiseSchedule::make(ScheduleConfig{}), 50).timesteps, s.timesteps);
}

TEST(RsactrlSchedule, AuthorsInversionUsesNegativeIndexPairs) {
  const ReferenceSchedule s = reference_schedule();
  const auto steps = inversion_steps(s.alphas_cumprod, s.timesteps, InversionMode::kAuthors);
  ASSERT_EQ(steps.size(), 50u);
  // docs/rsactrl.md ("Inversion"): (ā(1), ā(21)), (ā(981), ā(999)), (ā(961), ā(981)), …, (ā(21),
  // ā(41)).
  EXPECT_EQ(steps[0].timestep, 1);
  EXPECT_NEAR(steps[0].a, 0.9982960278, 1e-7);
  EXPECT_NEAR(steps[0].b, 0.9803807481, 1e-7);
  EXPECT_EQ(steps[1].timestep, 21);
  EXPECT_NEAR(steps[1].a, 0.0057755001, 1e-9);
  EXPECT_NEAR(steps[1].b, 0.0046600985, 1e-9);
  EXPECT_NEAR(steps[2].a, 0.0072817271, 1e-9);
  EXPECT_NEAR(steps[2].b, 0.0057755001, 1e-9);
  EXPECT_EQ(steps[49].timestep, 981);
  EXPECT_NEAR(steps[49].a, 0.9803807481, 1e-7);
  EXPECT_DOUBLE_EQ(steps[49].b, s.alphas_cumprod[41]);
  for (int i = 1; i < 50; ++i) {
    EXPECT_EQ(steps[i].timestep, 1 + 20 * i);
    EXPECT_DOUBLE_EQ(steps[i].a, s.alphas_cumprod[1 + 20 * (50 - i)]);
  }
}

TEST(RsactrlSchedule, SamplingStepUndoesTheStandardInversionStepForTheSameNoise) {
  const ReferenceSchedule s = reference_schedule();
  const auto inv = inversion_steps(s.alphas_cumprod, s.timesteps, InversionMode::kStandard);
  const auto samp = sampling_steps(s.alphas_cumprod, s.timesteps);
  at::manual_seed(2);
  const int K = static_cast<int>(inv.size());
  for (int i = 0; i + 1 < K; ++i) {
    const at::Tensor x = at::randn({2, 4, 8, 8}, at::kDouble), eps = at::randn({2, 4, 8, 8}, at::kDouble);
    const SamplingStep& back = samp[K - 1 - (i + 1)];  // execution order: index j at K − 1 − j
    ASSERT_EQ(back.timestep, inv[i + 1].timestep);
    const at::Tensor again = sampling_update(inversion_update(x, eps, inv[i]), eps, back);
    EXPECT_LT((again - x).abs().max().item<double>(), 1e-9) << "step " << i;
  }
  // The authors' pairs are not inverse to the sampler's (their depth semantics differ).
  const auto auth = inversion_steps(s.alphas_cumprod, s.timesteps, InversionMode::kAuthors);
  const at::Tensor x = at::randn({4}, at::kDouble), eps = at::randn({4}, at::kDouble);
  EXPECT_GT((sampling_update(inversion_update(x, eps, auth[1]), eps, samp[K - 2]) - x).abs().max().item<double>(), 1e-3);
}

TEST(RsactrlSchedule, StandardInversionWalksTheLevelsUp) {
  const ReferenceSchedule s = reference_schedule();
  const auto steps = inversion_steps(s.alphas_cumprod, s.timesteps, InversionMode::kStandard);
  for (int i = 0; i < 50; ++i) {
    EXPECT_EQ(steps[i].timestep, 1 + 20 * i);
    EXPECT_DOUBLE_EQ(steps[i].a, s.alphas_cumprod[1 + 20 * i]);
    EXPECT_DOUBLE_EQ(steps[i].b, s.alphas_cumprod[i == 49 ? 999 : 21 + 20 * i]);
  }
  EXPECT_NEAR(steps[49].a, 0.0057755001, 1e-9);
  EXPECT_NEAR(steps[49].b, 0.0046600985, 1e-9);
}

TEST(RsactrlSchedule, SamplingRunsNoisiestFirstAndEndsAtAlphaZero) {
  const ReferenceSchedule s = reference_schedule();
  const auto steps = sampling_steps(s.alphas_cumprod, s.timesteps);
  EXPECT_EQ(steps.front().timestep, 981);
  EXPECT_NEAR(steps.front().a, 0.0057755001, 1e-9);
  EXPECT_NEAR(steps.front().a_prev, 0.0072817271, 1e-9);
  EXPECT_EQ(steps.back().timestep, 1);
  EXPECT_NEAR(steps.back().a_prev, 0.99915, 1e-6);
}

TEST(RsactrlSchedule, DepthTableMatchesTheSpec) {
  const ReferenceSchedule s = reference_schedule();
  struct Row {
    int depth;
    double s_std, n_std;
    int64_t t_std;
    double s_auth, n_auth;
    int64_t t_auth;
  };
  // docs/rsactrl.md ("Depth and time shift") (values printed to 3 decimals).
  const std::vector<Row> table = {
      {5, 0.118, 0.988, 900, 0.073, 1.220, 999},  {15, 0.286, 0.946, 698, 0.091, 1.046, 959},
      {25, 0.525, 0.830, 493, 0.136, 0.924, 860}, {30, 0.651, 0.733, 390, 0.180, 0.861, 785},
      {35, 0.768, 0.610, 286, 0.255, 0.780, 679}, {40, 0.868, 0.462, 183, 0.387, 0.653, 512},
      {45, 0.946, 0.288, 83, 0.635, 0.424, 239}};
  for (const Row& r : table) {
    const StartLevel std_level =
        start_level(s.alphas_cumprod, s.timesteps, InversionMode::kStandard, r.depth);
    const StartLevel auth =
        start_level(s.alphas_cumprod, s.timesteps, InversionMode::kAuthors, r.depth);
    EXPECT_EQ(std_level.inversion_steps, 50 - r.depth);
    EXPECT_NEAR(std_level.signal, r.s_std, 5.01e-4) << "d " << r.depth;
    EXPECT_NEAR(std_level.noise, r.n_std, 5.01e-4) << "d " << r.depth;
    EXPECT_NEAR(static_cast<double>(std_level.equivalent_timestep), r.t_std, 1.0) << "d " << r.depth;
    EXPECT_NEAR(auth.signal, r.s_auth, 5.01e-4) << "d " << r.depth;
    EXPECT_NEAR(auth.noise, r.n_auth, 5.01e-4) << "d " << r.depth;
    EXPECT_NEAR(static_cast<double>(auth.equivalent_timestep), r.t_auth, 1.0) << "d " << r.depth;
  }
  const StartLevel clean = start_level(s.alphas_cumprod, s.timesteps, InversionMode::kAuthors, 50);
  EXPECT_EQ(clean.signal, 1.0);
  EXPECT_EQ(clean.noise, 0.0);
  EXPECT_THROW(start_level(s.alphas_cumprod, s.timesteps, InversionMode::kAuthors, 51), Error);
}

TEST(RsactrlSchedule, BadSchedulesAreRejected) {
  const ReferenceSchedule s = reference_schedule();
  EXPECT_THROW(inversion_steps(s.alphas_cumprod, {1, 1}, InversionMode::kAuthors), Error);
  EXPECT_THROW(inversion_steps(s.alphas_cumprod, {1, 1000}, InversionMode::kAuthors), Error);
  EXPECT_THROW(inversion_steps({0.5, 0.7}, {0, 1}, InversionMode::kAuthors), Error);
  EXPECT_THROW(parse_inversion_mode("reverse"), Error);
  EXPECT_EQ(parse_inversion_mode("standard"), InversionMode::kStandard);
}

TEST(RsactrlDepth, NoiseDifferenceRuleTakesTheFirstStepReachingTheMean) {
  // Rising then flat: mean = (1+2+3+4+4+4+4+4+4+4)/10 = 3.4, first ≥ 3.4 at k = 3 → d = 10 − 4.
  const std::vector<double> rising = {1, 2, 3, 4, 4, 4, 4, 4, 4, 4};
  NoiseDifferenceRule rule;
  rule.min_depth = 0;
  rule.max_depth = 10;
  const DepthChoice c = choose_depth(rising, rule);
  EXPECT_EQ(c.crossing_step, 3);
  EXPECT_EQ(c.depth, 6);
  EXPECT_DOUBLE_EQ(c.mean_difference, 3.4);
  rule.max_depth = 5;
  EXPECT_EQ(choose_depth(rising, rule).depth, 5);  // clamped
  // A constant curve reaches its mean at once: the shallowest inversion (deepest d).
  rule.max_depth = 10;
  EXPECT_EQ(choose_depth(std::vector<double>(10, 2.0), rule).depth, 9);
  EXPECT_THROW(choose_depth({}, rule), Error);
  EXPECT_THROW(choose_depth({1.0, NAN}, NoiseDifferenceRule{0, 2}), Error);
  rule.max_depth = 11;
  EXPECT_THROW(choose_depth(rising, rule), Error);
}

TEST(RsactrlDepth, SearchScoreAndPickFollowTheCode) {
  // δ = |m_p − m_x| = {0.05, 0.2, 0.05}: mean 0.1, std sqrt(0.005), stable 2, final 0.05.
  const DepthScore s = score_depth(35, {0.10, 0.30, 0.20}, {0.05, 0.10, 0.15});
  EXPECT_NEAR(s.mean, 0.1, 1e-12);
  EXPECT_NEAR(s.std, std::sqrt(0.005), 1e-12);
  EXPECT_EQ(s.stable, 2);
  EXPECT_NEAR(s.final, 0.05, 1e-12);
  EXPECT_NEAR(s.score, 0.03 + 0.2 * std::sqrt(0.005) + 0.1 + 0.01, 1e-12);
  auto score = [](int d, double v) { DepthScore x; x.depth = d; x.score = v; return x; };
  EXPECT_EQ(pick_searched_depth({score(5, 2.0), score(10, 1.0), score(15, 1.1)}), 15);  // ρ < 1.2
  EXPECT_EQ(pick_searched_depth({score(5, 2.0), score(10, 1.0), score(15, 1.3)}), 10);  // 1.2 ≤ ρ
  EXPECT_EQ(pick_searched_depth({score(5, 2.0), score(10, 1.0), score(15, 1.6)}), 10);  // ρ > 1.5
  EXPECT_EQ(pick_searched_depth({score(5, 2.0), score(10, 1.0)}), 10);  // deepest tried
  EXPECT_THROW(score_depth(5, {1.0}, {}), Error);
}

}  // namespace
}  // namespace a3d::diffusion
