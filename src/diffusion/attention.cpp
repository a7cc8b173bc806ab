#include "diffusion/attention.h"

#include <sstream>

#include "core/error.h"

namespace a3d::diffusion {

namespace {

bool reduced_precision(at::ScalarType type) {
  return type == at::kBFloat16 || type == at::kHalf;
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
  const int64_t t = q.size(1);
  const int64_t chunk = query_chunk <= 0 ? t : std::min(query_chunk, t);
  const bool widen = reduced_precision(q.scalar_type());
  // Scores and softmax in f32 for reduced-precision inputs; the probabilities go back to v's dtype
  // for p·v (a convex combination of v rows loses nothing that v's own rounding did not).
  const at::Tensor kt = (widen ? k.to(at::kFloat) : k).transpose(1, 2);
  auto rows = [&](const at::Tensor& q_rows) {
    at::Tensor scores = at::matmul(widen ? q_rows.to(at::kFloat) : q_rows, kt).mul_(scale);
    at::Tensor p = at::softmax(scores, -1);
    return at::matmul(widen ? p.to(v.scalar_type()) : p, v);
  };
  if (chunk == t) return rows(q);
  at::Tensor out = at::empty({q.size(0), t, v.size(2)}, v.options());
  for (int64_t start = 0; start < t; start += chunk) {
    const int64_t len = std::min(chunk, t - start);
    out.narrow(1, start, len).copy_(rows(q.narrow(1, start, len)));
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
