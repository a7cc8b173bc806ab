// attention(): oneDNN's tiled route equals the plain softmax(q·kᵀ·scale)·v in f32, and in bf16 up to
// the rounding of its output (the scores and the softmax stay f32), for contiguous and strided
// inputs, degenerate sizes and tilings with a remainder tile.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include "core/error.h"
#include "diffusion/attention.h"
#include "support/expect_error.h"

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

TEST(Attention, StridedInputsEqualContiguousOnes) {
  at::manual_seed(12);
  // Views as the callers make them: tokens narrowed out of a larger sequence, heads interleaved,
  // and one with no unit stride at all (copied).
  const at::Tensor big = at::randn({2, 500, 64});
  const at::Tensor q = big.narrow(1, 100, 200);
  const at::Tensor k = at::randn({2, 64, 150}).transpose(1, 2);
  const at::Tensor v = at::randn({150, 2, 32}).permute({1, 0, 2});
  const at::Tensor v_no_unit_stride = at::randn({2, 150, 64}).narrow(2, 0, 64).slice(2, 0, 64, 2);
  for (at::ScalarType type : {at::kFloat, at::kBFloat16}) {
    const at::Tensor qt = q.to(type), kt = k.to(type), vt = v.to(type), vn = v_no_unit_stride.to(type);
    const double bound = type == at::kFloat ? 1e-6 : 5e-3;
    EXPECT_LT(rel_l2(attention(qt, kt, vt, 0.2, 0), plain_attention(qt, kt, vt, 0.2)), bound) << type;
    EXPECT_LT(rel_l2(attention(qt, kt, vn, 0.2, 3), plain_attention(qt, kt, vn, 0.2)), bound) << type;
  }
}

TEST(Attention, DegenerateSizesEqualThePlainFormula) {
  at::manual_seed(14);
  // One query, one key (size-1 dimensions whose strides ATen leaves arbitrary), no rows.
  const at::Tensor q1 = at::randn({3, 8, 16}).narrow(1, 2, 1), k1 = at::randn({3, 16, 5}).transpose(1, 2).narrow(1, 4, 1);
  const at::Tensor v1 = at::randn({3, 1, 16});
  EXPECT_LT(rel_l2(attention(q1, k1, v1, 0.5, 0), plain_attention(q1, k1, v1, 0.5)), 1e-6);
  const at::Tensor q = at::randn({2, 7, 16}), k = at::randn({2, 1, 16});
  EXPECT_LT(rel_l2(attention(q, k, k, 0.5, 0), k.expand({2, 7, 16})), 1e-6);  // softmax over one key is 1
  EXPECT_EQ(attention(at::randn({0, 7, 16}), at::randn({0, 3, 16}), at::randn({0, 3, 8}), 0.5, 0).sizes(),
            (at::IntArrayRef{0, 7, 8}));
}

TEST(Attention, Bf16KeepsScoresAndSoftmaxInF32) {
  at::manual_seed(13);
  // Logits of ±50 or so: a bf16 score (8 significant bits) is off by up to 0.2 there, which moves
  // the softmax far more than rounding the output once.
  const at::Tensor q = (at::randn({2, 129, 32}) * 3).to(at::kBFloat16), k = (at::randn({2, 100, 32}) * 3).to(at::kBFloat16);
  const at::Tensor v = at::randn({2, 100, 32}).to(at::kBFloat16);
  const at::Tensor out = attention(q, k, v, 0.3, 5);
  EXPECT_EQ(out.scalar_type(), at::kBFloat16);
  const at::Tensor expected = plain_attention(q, k, v, 0.3);
  const double error = rel_l2(out, expected);
  EXPECT_LT(error, 4e-3);  // the output's own rounding is ≈ 2⁻⁹ relative
  const at::Tensor bf16_scores = (at::bmm(q.to(at::kFloat), k.to(at::kFloat).transpose(1, 2)) * 0.3).to(at::kBFloat16);
  const at::Tensor with_bf16_scores = at::bmm(at::softmax(bf16_scores.to(at::kFloat), -1), v.to(at::kFloat));
  EXPECT_GT(rel_l2(with_bf16_scores, expected), 4 * error) << "the case must tell f32 scores from bf16 ones";
}

TEST(Attention, IncompatibleShapesAndDtypesAreInvalidArgument) {
  const at::Tensor q = at::randn({2, 10, 8}), k = at::randn({2, 12, 8});
  EXPECT_THROW(attention(q, k, at::randn({2, 11, 8}), 1.0, 0), Error);
  EXPECT_THROW(attention(q, at::randn({2, 12, 9}), at::randn({2, 12, 8}), 1.0, 0), Error);
  EXPECT_THROW(attention(q, k.to(at::kBFloat16), at::randn({2, 12, 8}), 1.0, 0), Error);
  EXPECT_THROW(attention(q, at::randn({2, 0, 8}), at::randn({2, 0, 8}), 1.0, 0), Error);  // no keys
  a3d::test::expect_invalid_argument("f32 or bf16",
                                [&] { attention(q.to(at::kHalf), k.to(at::kHalf), k.to(at::kHalf), 1.0, 0); });
}

}  // namespace
}  // namespace a3d::diffusion
