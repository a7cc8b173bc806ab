// RSActrl's rewired cross-frame self-attention (docs/rsactrl.md, "Rewired self-attention") as a
// SelfAttentionHook.
//
// Frame layout (docs/rsactrl.md, "Frame layout"): one UNet group holds all N = 2V frames of one
// guidance branch, frame index 2v + f (f = 0 source, f = 1 articulation), so attn1's q, k, v are
// [G·heads, N·L, D] with token (2v + f)·L + l. For every (group, head) row independently:
//   source frame v        attends to [S_0 … S_{V−1}]                       (vanilla MVDream)
//   articulation frame v  attends to [A_0 … A_{v−1}, S_v, A_{v+1} … A_{V−1}] (rewiring on)
//                         attends to [A_0 … A_{V−1}]                       (rewiring off)
#pragma once

#include <climits>
#include <cstdint>
#include <memory>
#include <vector>

#include <ATen/ATen.h>

#include "diffusion/attention.h"

namespace a3d::diffusion {

enum class RewireForm {
  // Each articulation query block is computed once against its own key set (1/V of the work).
  kEfficient,
  // What the authors' code does: for each view v, all V articulation query blocks are attended
  // against view v's key set and all rows but view v's are thrown away. Kept for benchmarks.
  kStraightforward,
};

// Which attn1 layers (call order, docs/diffusion.md "Self-attention call order") and which
// articulation DDIM steps (0-based, in sampling order) rewire. Half-open ranges; the defaults
// select everything, as the authors ran.
struct RewireSchedule {
  int layer_begin = 0, layer_end = INT_MAX;
  // When non-empty, exactly these layers rewire (the layer range is ignored): ablations such as
  // "0–3 ∪ 10–15" are unions the range cannot express.
  std::vector<int> layers;
  int step_begin = 0, step_end = INT_MAX;
  bool enabled = true;

  bool rewires(int layer, int step) const;
  void validate() const;  // kInvalidArgument on empty/negative ranges or negative layer ids
};

// Accumulates the wall time spent inside the hook (the whole attn1 call: norm1, projections and
// core), for benchmarks.
struct AttentionTimer {
  double seconds = 0;
  int64_t calls = 0;
};

// The rewired attention for one attn1 call: q, k, v [B, 2V·L, D] in the layout above.
at::Tensor rsactrl_self_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                  int64_t views, int64_t tokens_per_view, bool rewire,
                                  RewireForm form, int64_t query_chunk);

// The rewired attn1 call at the level where the authors' cost lives: hidden is the block input
// before norm1, [G, 2V·L, C] in the layout above, ops the module's norm1/projections; returns attn1's
// output [G, 2V·L, C] (before the residual).
//   kEfficient: norm1 and the projections once over all 2V·L tokens, then the rewired core above.
//   kStraightforward, as the authors' per-view loop: the source frames once; for each view v the
//     articulation queries norm1(A_0 … A_{V−1}) and the key set norm1(A_0 … S_v … A_{V−1}) are
//     normalised and projected again, all V·L queries attend, to_out runs on all rows, and only
//     view v's rows are kept.
at::Tensor rsactrl_self_attention_call(const at::Tensor& hidden, const SelfAttentionOps& ops,
                                       int64_t views, int64_t tokens_per_view, bool rewire,
                                       RewireForm form, int64_t query_chunk);

// A hook (whole-call form, rsactrl_self_attention_call) for one UNet call at articulation step `step`. The UNet must be called with the RSActrl
// frame layout and num_frames = 2V. Throws kInvalidArgument from inside the UNet when the site's
// frame count is odd or the tensor shapes do not match the site.
SelfAttentionHook make_rsactrl_hook(const RewireSchedule& schedule, int step,
                                    RewireForm form = RewireForm::kEfficient,
                                    std::shared_ptr<AttentionTimer> timer = nullptr);

}  // namespace a3d::diffusion
