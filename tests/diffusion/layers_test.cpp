// The f32 Linear's oneDNN route (a 1×1 convolution over a channels-last view) computes the same
// product as at::linear, for every input layout and rank it meets, with and without bias.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "diffusion/layers.h"

namespace a3d::diffusion {
namespace {

double rel_l2(const at::Tensor& a, const at::Tensor& b) {
  return (a - b).norm().item<double>() / b.norm().item<double>();
}

Linear random_linear(int64_t in, int64_t out, bool bias) {
  Linear l;
  l.weight = at::randn({out, in}).mul_(0.05);
  if (bias) l.bias = at::randn({out});
  return l;
}

TEST(Linear, F32OneDnnRouteEqualsBlasLinear) {
  at::manual_seed(7);
  for (bool bias : {true, false}) {
    const Linear l = random_linear(320, 1280, bias);
    // Rank 3 (tokens), rank 2, a non-contiguous view, and a row count below the oneDNN threshold.
    const at::Tensor tokens = at::randn({2, 1024, 320});
    const at::Tensor rows = at::randn({700, 320});
    const at::Tensor strided = at::randn({320, 2, 600}).permute({1, 2, 0});
    const at::Tensor few = at::randn({3, 320});
    for (const at::Tensor& x : {tokens, rows, strided, few}) {
      const at::Tensor y = l(x);
      const at::Tensor expected = at::linear(x, l.weight, l.bias);
      ASSERT_EQ(y.sizes(), expected.sizes());
      EXPECT_LT(rel_l2(y, expected), 1e-6) << "input " << x.sizes() << (bias ? " with" : " without") << " bias";
    }
  }
}

TEST(Linear, Bf16KeepsItsDtypeAndMatchesF32) {
  at::manual_seed(8);
  const Linear f32 = random_linear(64, 96, true);
  Linear bf16{f32.weight.to(at::kBFloat16), f32.bias.to(at::kBFloat16)};
  const at::Tensor x = at::randn({512, 64});
  const at::Tensor y = bf16(x.to(at::kBFloat16));
  EXPECT_EQ(y.scalar_type(), at::kBFloat16);
  EXPECT_LT(rel_l2(y.to(at::kFloat), f32(x)), 2e-2);
}

}  // namespace
}  // namespace a3d::diffusion
