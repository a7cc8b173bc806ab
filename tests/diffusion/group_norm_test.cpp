// group_norm_bf16: equals f32 GroupNorm (and SiLU after it) of the same bf16 values up to the
// rounding of its output, in both layouts the UNet and the VAE use, and rejects what it cannot
// normalise.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "core/error.h"
#include "diffusion/group_norm.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

double rel_l2(const at::Tensor& a, const at::Tensor& b) {
  return (a.to(at::kFloat) - b).norm().item<double>() / b.norm().item<double>();
}

TEST(GroupNormBf16, EqualsF32GroupNormOfTheSameValuesInBothLayouts) {
  at::manual_seed(21);
  struct Case {
    std::vector<int64_t> shape;
    int64_t groups;
    double offset;  // a common mean far from 0 tests the variance's cancellation
  };
  for (const Case& c : {Case{{2, 64, 7, 5}, 32, 0.0}, Case{{3, 96, 16, 16}, 32, 20.0}, Case{{1, 320, 32, 32}, 32, 3.0},
                        Case{{2, 32, 300}, 8, -5.0}}) {
    const at::Tensor x = (at::randn(c.shape) * 2 + c.offset).to(at::kBFloat16);
    const int64_t channels = c.shape[1];
    const at::Tensor weight = at::randn({channels}), bias = at::randn({channels});
    const at::Tensor normalised = at::group_norm(x.to(at::kFloat), c.groups, weight, bias, 1e-6);
    std::vector<at::Tensor> inputs{x};
    if (x.dim() == 4) inputs.push_back(x.contiguous(at::MemoryFormat::ChannelsLast));
    for (const at::Tensor& in : inputs)
      for (bool silu : {false, true}) {
      const at::Tensor expected = silu ? at::silu(normalised) : normalised;
      const at::Tensor y = group_norm_bf16(in, c.groups, weight, bias, 1e-6, silu);
      ASSERT_EQ(y.scalar_type(), at::kBFloat16);
      ASSERT_EQ(y.sizes(), x.sizes());
      EXPECT_EQ(y.is_contiguous(), in.is_contiguous()) << "keeps the input's layout";
      // One rounding to bf16 (2⁻⁹ relative at most, ≈ 2.3e-3 rms) is all that separates them.
      EXPECT_LT(rel_l2(y, expected), 3e-3) << at::IntArrayRef(c.shape) << " contiguous " << in.is_contiguous()
                                           << " silu " << silu;
      EXPECT_LT((y.to(at::kFloat) - expected).abs().max().item<double>(),
                expected.abs().max().item<double>() * 0.004 + 1e-3);
    }
  }
}

TEST(GroupNormBf16, BadInputIsInvalidArgument) {
  const at::Tensor w = at::ones({64}), b = at::zeros({64});
  const auto expect_invalid = [](auto&& call) { a3d::test::expect_invalid_argument("group_norm_bf16", call); };
  expect_invalid([&] { group_norm_bf16(at::randn({2, 64, 4, 4}), 32, w, b, 1e-5); });  // f32
  expect_invalid([&] { group_norm_bf16(at::randn({2, 60, 4, 4}).to(at::kBFloat16), 32, at::ones({60}), at::zeros({60}), 1e-5); });
  expect_invalid([&] { group_norm_bf16(at::randn({2, 64, 4, 4}).to(at::kBFloat16), 32, at::ones({32}), b, 1e-5); });
  expect_invalid([&] { group_norm_bf16(at::randn({64}).to(at::kBFloat16), 32, w, b, 1e-5); });
}

}  // namespace
}  // namespace a3d::diffusion
