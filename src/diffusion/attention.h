// Scaled dot-product attention for the UNet, computed in query chunks so that no full score matrix
// is ever materialised, and the hook point where RSActrl rewires self-attention.
#pragma once

#include <cstddef>
#include <functional>
#include <type_traits>
#include <utility>

#include <ATen/ATen.h>

namespace a3d::diffusion {

// softmax(q·kᵀ·scale)·v with q [B, T, D], k and v [B, S, D], S ≥ 1, f32 or bf16 → [B, T, D] in v's
// dtype, on oneDNN. Each of the B rows is processed in query tiles whose scores fit the last-level
// cache (16 MB of f32 scores) and never exceed what `query_chunk` queries of all B rows would hold
// (0 = no limit), so no score matrix larger than one tile is ever materialised; rows of softmax
// attention are independent, so the result does not depend on the tiling beyond floating-point
// reduction order. bf16 inputs get their scores and softmax in f32 (bf16 products, f32
// accumulation), as the reference computes q·kᵀ in f32: a bf16 score keeps 8 bits, which flattens
// a softmax over logits of a few hundred. The probabilities are rounded once, for p·v.
at::Tensor attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, double scale,
                     int64_t query_chunk);

// Where a self-attention (attn1) call happens: MVDream's 16 attn1 modules in call order
// (docs/diffusion.md, "Self-attention call order": layer 0 = input_blocks.1.1 … layer 15 =
// output_blocks.11.1).
struct SelfAttentionSite {
  int layer = 0;             // 0..15
  int64_t num_frames = 1;    // F: views per group (the multi-view group size)
  int64_t tokens_per_view = 0;  // L = H·W of this level
  int64_t heads = 0;
  int64_t query_chunk = 0;   // the chunk size the UNet would use (memory budget)
};

// The operations of one attn1 module, for hooks that replace the whole call (and so may project
// whatever token sets they build, as the authors' per-view loop does). Each works on any batch
// G' and token count T.
struct SelfAttentionOps {
  std::function<at::Tensor(const at::Tensor&)> norm;  // norm1: [G', T, C] → [G', T, C]
  // to_q / to_k / to_v followed by the head split: [G', T, C] → [G'·heads, T, d]
  std::function<at::Tensor(const at::Tensor&)> query, key, value;
  // head merge followed by to_out: [G'·heads, T, d] → [G', T, C]
  std::function<at::Tensor(const at::Tensor&)> output;
};

// A self-attention hook, in one of two forms:
// * core (constructed from a callable (q, k, v, site)): replaces attn1's core. q, k, v are
//   [G·heads, F·L, 64] (group-major then head; inside a group the token index is f·L + l); it
//   returns the attention output of the same shape. The default (no hook) is
//   attention(q, k, v, 1/8, site.query_chunk) over all F·L tokens of the group.
// * whole call (SelfAttentionHook::whole_call): replaces norm1, the projections and the core. It
//   receives the block input before norm1, hidden [G, F·L, C], and the module's ops, and returns
//   attn1's output [G, F·L, C] (before the residual).
class SelfAttentionHook {
 public:
  using Core = std::function<at::Tensor(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                        const SelfAttentionSite&)>;
  using WholeCall = std::function<at::Tensor(const at::Tensor& hidden, const SelfAttentionOps&,
                                             const SelfAttentionSite&)>;

  SelfAttentionHook() = default;
  SelfAttentionHook(std::nullptr_t) {}  // NOLINT: "no hook", as a std::function would accept
  template <class F>
    requires std::is_invocable_r_v<at::Tensor, F&, const at::Tensor&, const at::Tensor&,
                                   const at::Tensor&, const SelfAttentionSite&>
  SelfAttentionHook(F core) : core_(std::move(core)) {}  // NOLINT: lambdas convert, as before
  static SelfAttentionHook whole_call(WholeCall call);

  explicit operator bool() const { return static_cast<bool>(core_) || static_cast<bool>(call_); }
  bool replaces_whole_call() const { return static_cast<bool>(call_); }

  // Core form only (kFailedPrecondition otherwise).
  at::Tensor operator()(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                        const SelfAttentionSite& site) const;
  // Whole-call form only (kFailedPrecondition otherwise).
  at::Tensor call(const at::Tensor& hidden, const SelfAttentionOps& ops,
                  const SelfAttentionSite& site) const;

 private:
  Core core_;
  WholeCall call_;
};

}  // namespace a3d::diffusion
