// The rewired self-attention equals an explicit per-frame construction (docs/rsactrl.md, "Rewired
// self-attention").
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/rsactrl_attention.h"
#include "random_attn1.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

using a3d::test::RandomAttn1;

// Key frames (indices 2v + f inside one group) that frame (view, frame) attends to, written out
// from docs/rsactrl.md's sentences rather than from the implementation's block swapping.
std::vector<int64_t> key_frames(int64_t views, int64_t view, int64_t frame, bool rewire) {
  std::vector<int64_t> frames;
  for (int64_t i = 0; i < views; ++i) {
    if (frame == 0) frames.push_back(2 * i);
    else if (rewire && i == view) frames.push_back(2 * i);
    else frames.push_back(2 * i + 1);
  }
  return frames;
}

// Double-precision softmax attention, frame by frame.
at::Tensor explicit_rsactrl(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                            int64_t views, int64_t L, bool rewire) {
  const at::Tensor qd = q.to(at::kDouble), kd = k.to(at::kDouble), vd = v.to(at::kDouble);
  at::Tensor out = at::zeros({q.size(0), q.size(1), v.size(2)}, qd.options());
  const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(2)));
  for (int64_t view = 0; view < views; ++view) {
    for (int64_t frame = 0; frame < 2; ++frame) {
      std::vector<at::Tensor> ks, vs;
      for (int64_t f : key_frames(views, view, frame, rewire)) {
        ks.push_back(kd.narrow(1, f * L, L));
        vs.push_back(vd.narrow(1, f * L, L));
      }
      const at::Tensor keys = at::cat(ks, 1), values = at::cat(vs, 1);
      const at::Tensor queries = qd.narrow(1, (2 * view + frame) * L, L);
      const at::Tensor probs = at::softmax(at::matmul(queries, keys.transpose(1, 2)) * scale, -1);
      out.narrow(1, (2 * view + frame) * L, L).copy_(at::matmul(probs, values));
    }
  }
  return out.to(at::kFloat);
}

struct Case {
  int64_t views, tokens, chunk;
};

// The whole attn1 call of both forms (the efficient one projecting once, the authors' one
// re-normalising and re-projecting per view) equals the explicit per-frame construction applied to
// the projected tokens: norm1 and the projections are token-wise, so projecting a key set built
// from blocks equals building it from projected blocks.
TEST(RsactrlAttention, WholeCallFormsEqualTheExplicitConstruction) {
  at::manual_seed(17);
  const std::vector<Case> cases = {{1, 5, 0}, {2, 6, 4}, {3, 4, 1}, {4, 9, 7}, {8, 4, 3}};
  for (const Case& c : cases) {
    for (bool rewire : {true, false}) {
      const int64_t G = 2, C = 16, T = 2 * c.views * c.tokens;
      const RandomAttn1 attn1(C, 2);
      const SelfAttentionOps ops = attn1.ops();
      const at::Tensor hidden = at::randn({G, T, C}) * 3 + 0.5;
      const at::Tensor x = ops.norm(hidden);
      const at::Tensor expected = ops.output(
          explicit_rsactrl(ops.query(x), ops.key(x), ops.value(x), c.views, c.tokens, rewire));
      for (RewireForm form : {RewireForm::kEfficient, RewireForm::kStraightforward}) {
        const at::Tensor got =
            rsactrl_self_attention_call(hidden, ops, c.views, c.tokens, rewire, form, c.chunk);
        ASSERT_EQ(got.sizes(), hidden.sizes());
        EXPECT_LT((got - expected).abs().max().item<double>(), 5e-5)
            << "V " << c.views << " L " << c.tokens << " chunk " << c.chunk << " rewire "
            << rewire << " form " << static_cast<int>(form);
      }
    }
  }
  const RandomAttn1 attn1(8, 2);
  // Token count 10 for V = 2, L = 3.
  a3d::test::expect_invalid_argument("", [&] {
    rsactrl_self_attention_call(at::randn({2, 10, 8}), attn1.ops(), 2, 3, true, RewireForm::kStraightforward, 0);
  });
}

// bf16 q/k/v (the UNet's bf16 precision mode): scores and softmax stay in f32. Logits 1000, 1001,
// 1002 are exact f32 products of bf16-representable inputs but collapse onto bf16's grid of 4 at
// that magnitude, so a bf16 softmax would give weights near (1/3, 1/3, 1/3) instead of
// (0.090, 0.245, 0.665).
TEST(RsactrlAttention, Bf16InputsKeepSoftmaxInF32) {
  const at::Tensor q = at::tensor({1.0f, 1.0f}).view({1, 1, 2});
  const at::Tensor k = at::tensor({1000.0f, 0.0f, 1000.0f, 1.0f, 1000.0f, 2.0f}).view({1, 3, 2});
  const at::Tensor v = at::tensor({1.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 1.0f}).view({1, 3, 3});
  const at::Tensor reference = attention(q, k, v, 1.0, 0);
  const at::Tensor got = attention(q.to(at::kBFloat16), k.to(at::kBFloat16), v.to(at::kBFloat16), 1.0, 0);
  EXPECT_EQ(got.scalar_type(), at::kBFloat16);
  // bf16 output rounding: relative 2^-8.
  EXPECT_LT((got.to(at::kFloat) - reference).abs().max().item<double>(), 4e-3);
  EXPECT_NEAR(reference[0][0][2].item<double>(), std::exp(2.0) / (1 + std::exp(1.0) + std::exp(2.0)),
              1e-6);

  // Random bf16 tensors through both rewired forms and query chunks: equal to the f32 result of
  // the same (bf16-rounded) inputs within bf16 output precision.
  at::manual_seed(23);
  const int64_t V = 4, L = 8, D = 16, T = 2 * V * L;
  const at::Tensor qb = (at::randn({2, T, D}) * 2).to(at::kBFloat16),
                   kb = (at::randn({2, T, D}) * 2).to(at::kBFloat16),
                   vb = at::randn({2, T, D}).to(at::kBFloat16);
  const at::Tensor expected = explicit_rsactrl(qb.to(at::kFloat), kb.to(at::kFloat), vb.to(at::kFloat), V, L, true);
  for (RewireForm form : {RewireForm::kEfficient, RewireForm::kStraightforward}) {
    for (int64_t chunk : {0, 5}) {
      const at::Tensor out = rsactrl_self_attention(qb, kb, vb, V, L, true, form, chunk);
      EXPECT_EQ(out.scalar_type(), at::kBFloat16);
      const double err = (out.to(at::kFloat) - expected).abs().max().item<double>();
      EXPECT_LT(err, 2e-2) << "form " << static_cast<int>(form) << " chunk " << chunk;
    }
  }
  EXPECT_THROW(attention(qb, kb.to(at::kFloat), vb, 1.0, 0), Error);
}

TEST(RsactrlAttention, BothFormsEqualTheExplicitConstruction) {
  at::manual_seed(7);
  const std::vector<Case> cases = {{1, 5, 0}, {2, 6, 0},  {2, 6, 4},  {3, 4, 1},
                                   {4, 9, 7}, {4, 16, 16}, {5, 3, 100}, {8, 4, 3}};
  for (const Case& c : cases) {
    for (bool rewire : {true, false}) {
      const int64_t B = 3, D = 16, T = 2 * c.views * c.tokens;
      // Scaled so the softmax is far from uniform (a wrong key set would show).
      const at::Tensor q = at::randn({B, T, D}) * 2, k = at::randn({B, T, D}) * 2,
                       v = at::randn({B, T, D});
      const at::Tensor expected = explicit_rsactrl(q, k, v, c.views, c.tokens, rewire);
      for (RewireForm form : {RewireForm::kEfficient, RewireForm::kStraightforward}) {
        const at::Tensor got =
            rsactrl_self_attention(q, k, v, c.views, c.tokens, rewire, form, c.chunk);
        ASSERT_EQ(got.sizes(), expected.sizes());
        EXPECT_LT((got - expected).abs().max().item<double>(), 2e-5)
            << "V " << c.views << " L " << c.tokens << " chunk " << c.chunk << " rewire "
            << rewire << " form " << static_cast<int>(form);
      }
    }
  }
}

TEST(RsactrlAttention, ArticulatedViewSeesOnlyItsOwnSourceView) {
  at::manual_seed(3);
  const int64_t V = 4, L = 5, D = 8, T = 2 * V * L;
  const at::Tensor q = at::randn({2, T, D}), k = at::randn({2, T, D}), v = at::randn({2, T, D});
  const at::Tensor base = rsactrl_self_attention(q, k, v, V, L, true, RewireForm::kEfficient, 0);
  // Perturb the source frame of view 2 only: articulated views ≠ 2 must not change, articulated
  // view 2 and every source view must.
  at::Tensor k2 = k.clone(), v2 = v.clone();
  k2.narrow(1, (2 * 2) * L, L).add_(1.0);
  v2.narrow(1, (2 * 2) * L, L).add_(1.0);
  const at::Tensor moved = rsactrl_self_attention(q, k2, v2, V, L, true, RewireForm::kEfficient, 0);
  for (int64_t view = 0; view < V; ++view) {
    const double art = (moved - base).narrow(1, (2 * view + 1) * L, L).abs().max().item<double>();
    const double src = (moved - base).narrow(1, (2 * view) * L, L).abs().max().item<double>();
    if (view == 2) EXPECT_GT(art, 1e-3);
    else EXPECT_EQ(art, 0.0) << "articulated view " << view;
    EXPECT_GT(src, 1e-3) << "source view " << view;
  }
}

TEST(RsactrlAttention, IdenticalFramesGiveIdenticalOutputs) {
  at::manual_seed(5);
  const int64_t V = 3, L = 6, D = 8;
  // Both frames of every view carry the same tokens (the inversion's duplicated latents).
  auto duplicated = [&](const at::Tensor& per_view) {
    return per_view.unsqueeze(2).expand({2, V, 2, L, D}).reshape({2, 2 * V * L, D}).contiguous();
  };
  const at::Tensor q = duplicated(at::randn({2, V, L, D})), k = duplicated(at::randn({2, V, L, D})),
                   v = duplicated(at::randn({2, V, L, D}));
  const at::Tensor out =
      rsactrl_self_attention(q, k, v, V, L, true, RewireForm::kEfficient, 4).view({2, V, 2, L, D});
  // Equal up to float reduction order (query blocks of different sizes meet the GEMM).
  EXPECT_LT((out.select(2, 0) - out.select(2, 1)).abs().max().item<double>(), 1e-6);
}

TEST(RsactrlAttention, HookChecksFramesAndFollowsTheSchedule) {
  at::manual_seed(11);
  const int64_t V = 2, L = 3, T = 2 * V * L;
  const RandomAttn1 attn1(8, 2);
  const SelfAttentionOps ops = attn1.ops();
  const at::Tensor hidden = at::randn({2, T, 8});
  RewireSchedule schedule;
  schedule.layer_begin = 2;
  schedule.layer_end = 4;
  schedule.step_begin = 1;
  auto timer = std::make_shared<AttentionTimer>();
  SelfAttentionSite site;
  site.num_frames = 2 * V;
  site.tokens_per_view = L;
  const at::Tensor on =
      rsactrl_self_attention_call(hidden, ops, V, L, true, RewireForm::kEfficient, 0);
  const at::Tensor off =
      rsactrl_self_attention_call(hidden, ops, V, L, false, RewireForm::kEfficient, 0);
  ASSERT_FALSE(at::allclose(on, off));
  for (int step : {0, 1, 5}) {
    const SelfAttentionHook hook = make_rsactrl_hook(schedule, step, RewireForm::kEfficient, timer);
    ASSERT_TRUE(hook.replaces_whole_call());
    for (int layer : {0, 2, 3, 4}) {
      site.layer = layer;
      const bool expect_on = step >= 1 && layer >= 2 && layer < 4;
      EXPECT_TRUE(at::equal(hook.call(hidden, ops, site), expect_on ? on : off))
          << "step " << step << " layer " << layer;
    }
  }
  EXPECT_EQ(timer->calls, 12);
  schedule.layers = {0};
  EXPECT_TRUE(schedule.rewires(0, 1));
  EXPECT_FALSE(schedule.rewires(2, 1));

  const SelfAttentionHook hook = make_rsactrl_hook({}, 0);
  // The whole-call hook has no core to offer.
  a3d::test::expect_error(ErrorCode::kFailedPrecondition, "", [&] {
    const at::Tensor qkv = attn1.ops().query(hidden);
    hook(qkv, qkv, qkv, site);
  });
  site.num_frames = 3;
  EXPECT_THROW(hook.call(hidden, ops, site), Error);
  site.num_frames = 2 * V;
  site.tokens_per_view = L + 1;
  a3d::test::expect_invalid_argument("", [&] { hook.call(hidden, ops, site); });  // tokens_per_view mismatch
  RewireSchedule empty;
  empty.step_end = 0;
  EXPECT_THROW(make_rsactrl_hook(empty, 0), Error);
}

}  // namespace
}  // namespace a3d::diffusion
