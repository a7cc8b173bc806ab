// attention(): the tiled f32 route through oneDNN and the widened bf16 route both equal the plain
// softmax(q·kᵀ·scale)·v, for contiguous and strided inputs and for tilings with a remainder tile.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "core/error.h"
#include "diffusion/attention.h"

namespace a3d::diffusion {
namespace {

at::Tensor plain_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, double scale) {
  const at::Tensor qf = q.to(at::kFloat), kf = k.to(at::kFloat), vf = v.to(at::kFloat);
  return at::bmm(at::softmax(at::bmm(qf, kf.transpose(1, 2)) * scale, -1), vf);
}

double rel_l2(const at::Tensor& a, const at::Tensor& b) {
  return (a.to(at::kFloat) - b).norm().item<double>() / b.norm().item<double>();
}

TEST(Attention, F32TilesEqualThePlainFormula) {
  at::manual_seed(11);
  const at::Tensor q = at::randn({3, 300, 64}), k = at::randn({3, 260, 64}), v = at::randn({3, 260, 40});
  const at::Tensor expected = plain_attention(q, k, v, 0.125);
  // 0 = one tile per row; 7 queries per row of budget → tiles of 21 rows with a remainder.
  for (int64_t chunk : {0, 7, 1}) {
    const at::Tensor out = attention(q, k, v, 0.125, chunk);
    ASSERT_EQ(out.sizes(), expected.sizes());
    EXPECT_LT(rel_l2(out, expected), 1e-6) << "query_chunk " << chunk;
  }
}

TEST(Attention, F32StridedInputsEqualContiguousOnes) {
  at::manual_seed(12);
  // Views as the callers make them: tokens narrowed out of a larger sequence, heads interleaved.
  const at::Tensor big = at::randn({2, 500, 64});
  const at::Tensor q = big.narrow(1, 100, 200);
  const at::Tensor k = at::randn({2, 64, 150}).transpose(1, 2);
  const at::Tensor v = at::randn({150, 2, 32}).permute({1, 0, 2});
  const at::Tensor out = attention(q, k, v, 0.2, 0);
  EXPECT_LT(rel_l2(out, plain_attention(q.contiguous(), k.contiguous(), v.contiguous(), 0.2)), 1e-6);
}

TEST(Attention, Bf16KeepsScoresInF32) {
  at::manual_seed(13);
  const at::Tensor q = at::randn({2, 129, 32}), k = at::randn({2, 100, 32}), v = at::randn({2, 100, 32});
  const at::Tensor out = attention(q.to(at::kBFloat16), k.to(at::kBFloat16), v.to(at::kBFloat16), 0.3, 5);
  EXPECT_EQ(out.scalar_type(), at::kBFloat16);
  // The inputs' own bf16 rounding (8 bits) bounds the error, not the scores'.
  EXPECT_LT(rel_l2(out, plain_attention(q.to(at::kBFloat16), k.to(at::kBFloat16), v.to(at::kBFloat16), 0.3)), 1e-2);
}

TEST(Attention, IncompatibleShapesAreInvalidArgument) {
  const at::Tensor q = at::randn({2, 10, 8}), k = at::randn({2, 12, 8});
  EXPECT_THROW(attention(q, k, at::randn({2, 11, 8}), 1.0, 0), Error);
  EXPECT_THROW(attention(q, at::randn({2, 12, 9}), at::randn({2, 12, 8}), 1.0, 0), Error);
  EXPECT_THROW(attention(q, k.to(at::kBFloat16), at::randn({2, 12, 8}), 1.0, 0), Error);
}

}  // namespace
}  // namespace a3d::diffusion
