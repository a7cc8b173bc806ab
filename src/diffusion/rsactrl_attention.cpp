#include "diffusion/rsactrl_attention.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "core/error.h"

namespace a3d::diffusion {

bool RewireSchedule::rewires(int layer, int step) const {
  if (!enabled || step < step_begin || step >= step_end) return false;
  if (!layers.empty()) return std::find(layers.begin(), layers.end(), layer) != layers.end();
  return layer >= layer_begin && layer < layer_end;
}

void RewireSchedule::validate() const {
  if (layer_begin < 0 || layer_end <= layer_begin)
    invalid_argument("rewire schedule: layer range [{}, {}) is empty or negative", layer_begin,
                     layer_end);
  if (step_begin < 0 || step_end <= step_begin)
    invalid_argument("rewire schedule: step range [{}, {}) is empty or negative", step_begin,
                     step_end);
  for (int layer : layers)
    if (layer < 0) invalid_argument("rewire schedule: negative layer index {}", layer);
}

namespace {

void check_shapes(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, int64_t views,
                  int64_t tokens) {
  const bool ok = views >= 1 && tokens >= 1 && q.dim() == 3 && k.sizes() == q.sizes() &&
                  v.dim() == 3 && v.size(0) == q.size(0) && v.size(1) == q.size(1) &&
                  q.size(1) == 2 * views * tokens;
  if (!ok) {
    std::ostringstream shapes;
    shapes << "q " << q.sizes() << " k " << k.sizes() << " v " << v.sizes();
    invalid_argument("rsactrl attention: expected q, k, v [B, 2·{}·{}, D], got {}", views, tokens,
                     shapes.str());
  }
}

// [B, 2V·L, D] → the frame-f tokens of every view, contiguous [B, V·L, D] (view-major).
at::Tensor frame_tokens(const at::Tensor& t, int64_t views, int64_t tokens, int64_t frame) {
  return t.reshape({t.size(0), views, 2, tokens, t.size(2)})
      .select(2, frame)
      .reshape({t.size(0), views * tokens, t.size(2)});
}

}  // namespace

at::Tensor rsactrl_self_attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                                  int64_t views, int64_t tokens_per_view, bool rewire,
                                  RewireForm form, int64_t query_chunk) {
  check_shapes(q, k, v, views, tokens_per_view);
  const int64_t batch = q.size(0), dim = q.size(2), dim_v = v.size(2), L = tokens_per_view;
  const double scale = 1.0 / std::sqrt(static_cast<double>(dim));

  const at::Tensor q_src = frame_tokens(q, views, L, 0), k_src = frame_tokens(k, views, L, 0),
                   v_src = frame_tokens(v, views, L, 0);
  const at::Tensor q_art = frame_tokens(q, views, L, 1);
  // Owned copies: the efficient form swaps view blocks in and out of them.
  at::Tensor k_art = frame_tokens(k, views, L, 1), v_art = frame_tokens(v, views, L, 1);

  at::Tensor out = at::empty({batch, views, 2, L, dim_v}, q.options());
  out.select(2, 0).copy_(
      attention(q_src, k_src, v_src, scale, query_chunk).view({batch, views, L, dim_v}));

  at::Tensor out_art = out.select(2, 1);  // [B, V, L, Dv] view into `out`
  if (!rewire) {
    out_art.copy_(attention(q_art, k_art, v_art, scale, query_chunk).view({batch, views, L, dim_v}));
    return out.view({batch, 2 * views * L, dim_v});
  }

  if (form == RewireForm::kEfficient) {
    const at::Tensor k_art_kept = k_art.clone(), v_art_kept = v_art.clone();
    // Key set of view v = the articulation keys with block v replaced by source block v. Keys have
    // no positional encoding, so swapping one block in place (and back) gives exactly that set
    // for the cost of two L-row copies per view instead of building V full key sets.
    for (int64_t view = 0; view < views; ++view) {
      at::Tensor k_block = k_art.narrow(1, view * L, L), v_block = v_art.narrow(1, view * L, L);
      k_block.copy_(k_src.narrow(1, view * L, L));
      v_block.copy_(v_src.narrow(1, view * L, L));
      out_art.select(1, view).copy_(
          attention(q_art.narrow(1, view * L, L), k_art, v_art, scale, query_chunk));
      k_block.copy_(k_art_kept.narrow(1, view * L, L));
      v_block.copy_(v_art_kept.narrow(1, view * L, L));
    }
  } else {
    for (int64_t view = 0; view < views; ++view) {
      std::vector<at::Tensor> k_parts, v_parts;
      for (int64_t i = 0; i < views; ++i) {
        const at::Tensor& ks = i == view ? k_src : k_art;
        const at::Tensor& vs = i == view ? v_src : v_art;
        k_parts.push_back(ks.narrow(1, i * L, L));
        v_parts.push_back(vs.narrow(1, i * L, L));
      }
      const at::Tensor all_rows =
          attention(q_art, at::cat(k_parts, 1), at::cat(v_parts, 1), scale, query_chunk);
      out_art.select(1, view).copy_(all_rows.narrow(1, view * L, L));
    }
  }
  return out.view({batch, 2 * views * L, dim_v});
}

at::Tensor rsactrl_self_attention_call(const at::Tensor& hidden, const SelfAttentionOps& ops,
                                       int64_t views, int64_t tokens_per_view, bool rewire,
                                       RewireForm form, int64_t query_chunk) {
  const int64_t L = tokens_per_view;
  if (views < 1 || L < 1 || hidden.dim() != 3 || hidden.size(1) != 2 * views * L) {
    std::ostringstream shape;
    shape << hidden.sizes();
    invalid_argument("rsactrl attention: expected hidden states [G, 2·{}·{}, C], got {}", views, L,
                     shape.str());
  }
  if (form == RewireForm::kEfficient || !rewire) {
    const at::Tensor x = ops.norm(hidden);
    return ops.output(rsactrl_self_attention(ops.query(x), ops.key(x), ops.value(x), views, L,
                                             rewire, RewireForm::kEfficient, query_chunk));
  }
  const int64_t groups = hidden.size(0), channels = hidden.size(2);
  const at::Tensor frames = hidden.reshape({groups, views, 2, L, channels});
  const at::Tensor src = frames.select(2, 0).reshape({groups, views * L, channels});
  const at::Tensor art = frames.select(2, 1).reshape({groups, views * L, channels});
  at::Tensor out = at::empty({groups, views, 2, L, channels}, hidden.options());
  const at::Tensor xs = ops.norm(src);
  const at::Tensor q_src = ops.query(xs);
  const double scale = 1.0 / std::sqrt(static_cast<double>(q_src.size(2)));
  out.select(2, 0).copy_(ops.output(attention(q_src, ops.key(xs), ops.value(xs), scale, query_chunk))
                             .view({groups, views, L, channels}));
  for (int64_t view = 0; view < views; ++view) {
    // The key set of view v as the authors build it: the articulation tokens with block v taken
    // from the source frame, normalised and projected anew together with all the queries.
    at::Tensor context = art.clone();
    context.narrow(1, view * L, L).copy_(src.narrow(1, view * L, L));
    const at::Tensor xq = ops.norm(art), xc = ops.norm(context);
    const at::Tensor all_rows =
        ops.output(attention(ops.query(xq), ops.key(xc), ops.value(xc), scale, query_chunk));
    out.select(2, 1).select(1, view).copy_(all_rows.narrow(1, view * L, L));
  }
  return out.view({groups, 2 * views * L, channels});
}

SelfAttentionHook make_rsactrl_hook(const RewireSchedule& schedule, int step, RewireForm form,
                                    std::shared_ptr<AttentionTimer> timer) {
  schedule.validate();
  return SelfAttentionHook::whole_call([schedule, step, form, timer](const at::Tensor& hidden,
                                                                     const SelfAttentionOps& ops,
                                                                     const SelfAttentionSite& site) {
    if (site.num_frames < 2 || site.num_frames % 2 != 0)
      invalid_argument("rsactrl attention at layer {}: num_frames {} is not 2·views", site.layer,
                       site.num_frames);
    const auto start = std::chrono::steady_clock::now();
    at::Tensor out = rsactrl_self_attention_call(hidden, ops, site.num_frames / 2,
                                                 site.tokens_per_view,
                                                 schedule.rewires(site.layer, step), form,
                                                 site.query_chunk);
    if (timer) {
      timer->seconds +=
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      ++timer->calls;
    }
    return out;
  });
}

}  // namespace a3d::diffusion
