#include "diffusion/attention.h"

#include <algorithm>
#include <optional>
#include <sstream>

#include <oneapi/dnnl/dnnl.hpp>

#include "core/error.h"

namespace a3d::diffusion {

namespace {

// The scores of one query tile of one (batch·head) row are kept this small so that q·kᵀ, the
// softmax and p·v of the tile run in the last-level cache. Batching all rows of a memory-budget
// chunk instead (a [10, 409, 16384] f32 score block, 268 MB) streamed every score through DRAM
// about six times and allocated fresh pages per chunk: 3.5× slower at the 32×32 level here
// (benchmarks/diffusion/REPORT.md, "attention tiling").
constexpr int64_t kScoreTileBytes = int64_t{16} << 20;

using dnnl::memory;

memory::data_type onednn_type(at::ScalarType type) {
  if (type == at::kFloat) return memory::data_type::f32;
  if (type == at::kBFloat16) return memory::data_type::bf16;
  invalid_argument("attention: {} inputs are not supported (f32 or bf16)", c10::toString(type));
}

// A 2-D matrix view of a [rows, cols] tensor for oneDNN: its strides as they are when one of them
// is 1 (oneDNN reads plain layouts in any order), else a contiguous copy.
at::Tensor plain_matrix(const at::Tensor& x) {
  return x.stride(0) == 1 || x.stride(1) == 1 ? x : x.contiguous();
}

// A size-1 dimension's stride means nothing to ATen (any value) but is checked by oneDNN, so it is
// given the dense one.
memory::desc matrix_desc(int64_t rows, int64_t cols, memory::data_type type, int64_t row_stride,
                         int64_t col_stride) {
  if (cols == 1) col_stride = 1;
  if (rows == 1) row_stride = cols * col_stride;
  return memory::desc({rows, cols}, type, {row_stride, col_stride});
}

// The three oneDNN primitives of one query tile of `len` queries against every key of a row:
// scores = q·kᵀ·scale (f32 out, f32 accumulation for bf16 inputs too, as the reference computes
// q·kᵀ in f32), probabilities = softmax(scores) (f32 inside, written once in the inputs' dtype),
// out = probabilities·v (f32 accumulation). Built once per tile shape and call; executed for
// every row and tile with that shape. Everything runs inside oneDNN on one tile buffer, so no
// score is widened, copied or rounded in between (the ATen route widened q and k, sent the
// scores through a 1×1 convolution and copied the probabilities to bf16 for p·v: half the
// attention time in bf16, benchmarks/diffusion/REPORT.md).
class TileKernels {
 public:
  TileKernels(const dnnl::engine& engine, int64_t len, const at::Tensor& q, const at::Tensor& k,
              const at::Tensor& v, const at::Tensor& out, float scale)
      : engine_(engine) {
    const memory::data_type io = onednn_type(v.scalar_type());
    const int64_t keys = k.size(0), dk = k.size(1), dv = v.size(1);
    query_ = matrix_desc(len, dk, io, q.stride(0), q.stride(1));
    keys_t_ = matrix_desc(dk, keys, io, k.stride(1), k.stride(0));
    scores_ = matrix_desc(len, keys, memory::data_type::f32, keys, 1);
    probs_ = matrix_desc(len, keys, io, keys, 1);
    values_ = matrix_desc(keys, dv, io, v.stride(0), v.stride(1));
    out_ = matrix_desc(len, dv, io, out.stride(0), out.stride(1));
    dnnl::primitive_attr scaled;
    scaled.set_output_scales(0, {scale});
    scores_op_ = dnnl::matmul({dnnl::matmul::desc(query_, keys_t_, scores_), scaled, engine_});
    softmax_op_ = dnnl::softmax_v2_forward({{dnnl::prop_kind::forward_inference, dnnl::algorithm::softmax_accurate,
                                             scores_, probs_, 1},
                                            engine_});
    mix_op_ = dnnl::matmul({dnnl::matmul::desc(probs_, values_, out_), engine_});
  }

  void run(dnnl::stream& stream, void* q, void* k, void* v, void* scores, void* probs, void* out) const {
    const memory scores_mem(scores_, engine_, scores), probs_mem(probs_, engine_, probs);
    scores_op_.execute(stream, {{DNNL_ARG_SRC, memory(query_, engine_, q)},
                                {DNNL_ARG_WEIGHTS, memory(keys_t_, engine_, k)},
                                {DNNL_ARG_DST, scores_mem}});
    softmax_op_.execute(stream, {{DNNL_ARG_SRC, scores_mem}, {DNNL_ARG_DST, probs_mem}});
    mix_op_.execute(stream, {{DNNL_ARG_SRC, probs_mem},
                             {DNNL_ARG_WEIGHTS, memory(values_, engine_, v)},
                             {DNNL_ARG_DST, memory(out_, engine_, out)}});
  }

 private:
  dnnl::engine engine_;
  memory::desc query_, keys_t_, scores_, probs_, values_, out_;
  dnnl::matmul scores_op_, mix_op_;
  dnnl::softmax_v2_forward softmax_op_;
};

char* element(const at::Tensor& x, int64_t row) {
  return static_cast<char*>(x.data_ptr()) + row * x.stride(0) * x.element_size();
}

std::string shapes_of(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  std::ostringstream shapes;
  shapes << "q " << q.sizes() << " " << q.scalar_type() << ", k " << k.sizes() << " " << k.scalar_type()
         << ", v " << v.sizes() << " " << v.scalar_type();
  return shapes.str();
}

// Every row in tiles of `tile` queries (the last one shorter) through one set of kernels per tile
// shape: the rows of one tensor share their strides (plain_matrix copies every row alike).
void attend_rows(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, float scale, int64_t tile,
                 at::Tensor& out) {
  const int64_t batch = q.size(0), t = q.size(1), keys = k.size(1);
  // Reused by every tile and row; an f32 softmax runs in place.
  at::Tensor scores = at::empty({tile, keys}, q.options().dtype(at::kFloat));
  at::Tensor probs = v.scalar_type() == at::kFloat ? scores : at::empty({tile, keys}, v.options());
  const dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  dnnl::stream stream(engine);
  const at::Tensor q0 = plain_matrix(q[0]), k0 = plain_matrix(k[0]), v0 = plain_matrix(v[0]);
  const TileKernels full(engine, tile, q0, k0, v0, out[0], scale);
  std::optional<TileKernels> last;
  if (t % tile > 0) last.emplace(engine, t % tile, q0, k0, v0, out[0], scale);
  for (int64_t b = 0; b < batch; ++b) {
    const at::Tensor qb = b == 0 ? q0 : plain_matrix(q[b]), kb = b == 0 ? k0 : plain_matrix(k[b]),
                     vb = b == 0 ? v0 : plain_matrix(v[b]), ob = out[b];
    for (int64_t start = 0; start < t; start += tile) {
      const TileKernels& kernels = t - start >= tile ? full : *last;
      kernels.run(stream, element(qb, start), kb.data_ptr(), vb.data_ptr(), scores.data_ptr(), probs.data_ptr(),
                  element(ob, start));
    }
  }
  stream.wait();
}

}  // namespace

at::Tensor attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, double scale,
                     int64_t query_chunk) {
  if (q.dim() != 3 || k.dim() != 3 || v.dim() != 3 || q.size(0) != k.size(0) ||
      k.size(0) != v.size(0) || k.size(1) != v.size(1) || q.size(2) != k.size(2) ||
      q.scalar_type() != k.scalar_type() || k.scalar_type() != v.scalar_type() || k.size(1) == 0 ||
      k.size(2) == 0)
    invalid_argument("attention: incompatible shapes or dtypes {}", shapes_of(q, k, v));
  onednn_type(v.scalar_type());  // rejects other dtypes before any work
  const int64_t batch = q.size(0), t = q.size(1), keys = k.size(1);
  at::Tensor out = at::empty({batch, t, v.size(2)}, v.options());
  if (batch == 0 || t == 0 || v.size(2) == 0) return out;
  // query_chunk bounds the scores of all B rows at once; one row's tile may use that whole budget.
  const int64_t budget_rows = query_chunk <= 0 ? t : query_chunk * batch;
  const int64_t tile = std::clamp<int64_t>(kScoreTileBytes / (keys * 4), 1, std::min(budget_rows, t));
  try {
    attend_rows(q, k, v, static_cast<float>(scale), tile, out);
  } catch (const dnnl::error& e) {
    fail(ErrorCode::kFailedPrecondition, "attention: oneDNN cannot run {} on this CPU: {}", shapes_of(q, k, v),
         e.what());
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
