#include "diffusion/attention.h"

#include <algorithm>
#include <sstream>

#include "core/error.h"
#include "diffusion/layers.h"

namespace a3d::diffusion {

namespace {

bool reduced_precision(at::ScalarType type) {
  return type == at::kBFloat16 || type == at::kHalf;
}

// The scores of one query tile of one (batch·head) row are kept this small so that q·kᵀ, the
// softmax and p·v of the tile run in the last-level cache. Batching all rows of a memory-budget
// chunk instead (a [10, 409, 16384] f32 score block, 268 MB) streamed every score through DRAM
// about six times and allocated fresh pages per chunk: 3.5× slower at the 32×32 level here
// (benchmarks/diffusion/REPORT.md, "attention tiling").
constexpr int64_t kScoreTileBytes = int64_t{16} << 20;

// ATen sends a bf16 GEMM to oneDNN (f32 accumulation) only above 16³ multiply-adds; smaller ones
// go to a fallback that accumulates in bf16 (measured here: 6–12× the error of rounding the f32
// result once). A remainder tile that small runs p·v in f32 instead; it costs nothing.
constexpr int64_t kMinOneDnnGemm = 16 * 16 * 16;

// One (batch·head) row. The scores are f32 for every input dtype (reduced-precision q and k are
// widened, as the reference computes q·kᵀ in f32) and come from oneDNN: the keys, pre-scaled (one
// multiply per key instead of one per score), are the filters of q·kᵀ. p·v runs in v's dtype: f32
// with vᵀ as the filters, bf16 as oneDNN's bf16 matmul on probabilities rounded once (a convex
// combination of v rows loses nothing that v's own rounding did not).
void attend_row(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, double scale, int64_t tile,
                at::Tensor& probs, at::Tensor& probs_v, at::Tensor& out) {
  const bool widen = reduced_precision(v.scalar_type());
  const int64_t t = q.size(0), keys = k.size(0);
  const at::Tensor queries = q.to(at::kFloat);
  const at::Tensor key_filters = k.to(at::kFloat).mul(scale).contiguous().view({keys, k.size(1), 1, 1});
  const at::Tensor value_filters = widen ? at::Tensor() : v.t().contiguous().view({v.size(1), keys, 1, 1});
  for (int64_t start = 0; start < t; start += tile) {
    const int64_t len = std::min(tile, t - start);
    at::Tensor p = probs.narrow(0, 0, len);
    at::_softmax_out(p, image_as_rows(at::conv2d(rows_as_image(queries.narrow(0, start, len)), key_filters)), -1,
                     false);
    at::Tensor o = out.narrow(0, start, len);
    if (!widen) {
      o.copy_(image_as_rows(at::conv2d(rows_as_image(p), value_filters)));
    } else if (len * keys * v.size(1) > kMinOneDnnGemm) {
      at::Tensor pv = probs_v.narrow(0, 0, len);
      pv.copy_(p);
      at::mm_out(o, pv, v);
    } else {
      o.copy_(at::mm(p, v.to(at::kFloat)));
    }
  }
}

}  // namespace

at::Tensor attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, double scale,
                     int64_t query_chunk) {
  if (q.dim() != 3 || k.dim() != 3 || v.dim() != 3 || q.size(0) != k.size(0) ||
      k.size(0) != v.size(0) || k.size(1) != v.size(1) || q.size(2) != k.size(2) ||
      q.scalar_type() != k.scalar_type() || k.scalar_type() != v.scalar_type())
  {
    std::ostringstream shapes;
    shapes << "q " << q.sizes() << " " << q.scalar_type() << ", k " << k.sizes() << " "
           << k.scalar_type() << ", v " << v.sizes() << " " << v.scalar_type();
    invalid_argument("attention: incompatible shapes or dtypes {}", shapes.str());
  }
  const int64_t batch = q.size(0), t = q.size(1), keys = k.size(1);
  // query_chunk bounds the scores of all B rows at once; one row's tile may use that whole budget.
  const int64_t budget_rows = query_chunk <= 0 ? t : query_chunk * std::max<int64_t>(batch, 1);
  const int64_t tile = std::clamp<int64_t>(kScoreTileBytes / std::max<int64_t>(1, keys * 4), 1,
                                           std::max<int64_t>(std::min(budget_rows, t), 1));
  // Reused by every tile and row.
  at::Tensor probs = at::empty({tile, keys}, q.options().dtype(at::kFloat));
  at::Tensor probs_v = reduced_precision(v.scalar_type()) ? at::empty({tile, keys}, v.options()) : at::Tensor();
  at::Tensor out = at::empty({batch, t, v.size(2)}, v.options());
  for (int64_t b = 0; b < batch; ++b) {
    at::Tensor ob = out[b];
    attend_row(q[b], k[b], v[b], scale, tile, probs, probs_v, ob);
  }
  return out;
}

SelfAttentionHook SelfAttentionHook::whole_call(WholeCall call) {
  SelfAttentionHook hook;
  hook.call_ = std::move(call);
  return hook;
}

at::Tensor SelfAttentionHook::operator()(const at::Tensor& q, const at::Tensor& k,
                                         const at::Tensor& v, const SelfAttentionSite& site) const {
  if (!core_)
    fail(ErrorCode::kFailedPrecondition,
         "self-attention hook at layer {} replaces the whole attn1 call, not its core", site.layer);
  return core_(q, k, v, site);
}

at::Tensor SelfAttentionHook::call(const at::Tensor& hidden, const SelfAttentionOps& ops,
                                   const SelfAttentionSite& site) const {
  if (!call_)
    fail(ErrorCode::kFailedPrecondition,
         "self-attention hook at layer {} replaces the attention core, not the whole call",
         site.layer);
  return call_(hidden, ops, site);
}

}  // namespace a3d::diffusion
