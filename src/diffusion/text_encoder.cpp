#include "diffusion/text_encoder.h"

#include <cmath>
#include <limits>
#include <sstream>
#include <vector>

#include "core/error.h"
#include "diffusion/layers.h"

namespace a3d::diffusion {

namespace {

struct ResidualAttentionBlock {
  LayerNorm ln_1, ln_2;
  at::Tensor in_proj_weight, in_proj_bias;  // q, k, v row blocks
  Linear out_proj, c_fc, c_proj;

  ResidualAttentionBlock(Weights& w, const std::string& p, int64_t width)
      : ln_1(LayerNorm::take(w, p + "ln_1.", width)),
        ln_2(LayerNorm::take(w, p + "ln_2.", width)),
        in_proj_weight(w.take(p + "attn.in_proj_weight", {3 * width, width})),
        in_proj_bias(w.take(p + "attn.in_proj_bias", {3 * width})),
        out_proj(Linear::take(w, p + "attn.out_proj.", width, width)),
        c_fc(Linear::take(w, p + "mlp.c_fc.", width, 4 * width)),
        c_proj(Linear::take(w, p + "mlp.c_proj.", 4 * width, width)) {}

  at::Tensor operator()(const at::Tensor& x, const at::Tensor& causal_mask, int64_t heads) const {
    const int64_t b = x.size(0), t = x.size(1), c = x.size(2), d = c / heads;
    const at::Tensor qkv = at::linear(ln_1(x), in_proj_weight, in_proj_bias);  // [B, T, 3C]
    auto head_split = [&](int64_t i) {
      return qkv.narrow(-1, i * c, c).view({b, t, heads, d}).permute({0, 2, 1, 3}).reshape({b * heads, t, d});
    };
    // As nn.MultiheadAttention: q is scaled before the product, the mask is added to the scores.
    // Scores and softmax in f32 whatever the compute dtype: 77 tokens make them cheap, and a bf16
    // logit keeps only 8 bits.
    const at::Tensor q = head_split(0).to(at::kFloat).mul_(1.0 / std::sqrt(static_cast<double>(d)));
    const at::Tensor k = head_split(1).to(at::kFloat), v = head_split(2);
    const at::Tensor scores = at::baddbmm(causal_mask, q, k.transpose(1, 2));
    const at::Tensor o = at::bmm(at::softmax(scores, -1).to(v.scalar_type()), v).view({b, heads, t, d}).permute({0, 2, 1, 3}).reshape({b, t, c});
    at::Tensor h = x + out_proj(o);
    return c_proj(at::gelu(c_fc(ln_2(h)))).add_(h);
  }
};

}  // namespace

struct TextEncoder::Impl {
  TextConfig config;
  at::Tensor token_embedding, positional_embedding, causal_mask;
  std::vector<ResidualAttentionBlock> blocks;
  LayerNorm ln_final;
};

TextEncoder::TextEncoder(const TextConfig& c, Weights& w, const std::string& p) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.config = c;
  m.token_embedding = w.take(p + "token_embedding.weight", {c.vocab_size, c.width});
  m.positional_embedding = w.take(p + "positional_embedding", {c.context_length, c.width});
  for (int64_t i = 0; i < c.layers_run(); ++i)
    m.blocks.emplace_back(w, p + "transformer.resblocks." + std::to_string(i) + ".", c.width);
  m.ln_final = LayerNorm::take(w, p + "ln_final.", c.width);
  // Rebuilt here: the reference keeps it as a non-persistent buffer, so checkpoints lack it.
  m.causal_mask = at::full({c.context_length, c.context_length}, -std::numeric_limits<float>::infinity(),
                           m.token_embedding.options().dtype(at::kFloat))
                      .triu_(1);
}

TextEncoder::~TextEncoder() = default;
TextEncoder::TextEncoder(TextEncoder&&) noexcept = default;
TextEncoder& TextEncoder::operator=(TextEncoder&&) noexcept = default;
const TextConfig& TextEncoder::config() const { return impl_->config; }

at::Tensor TextEncoder::encode(const at::Tensor& tokens) const {
  const Impl& m = *impl_;
  if (tokens.dim() != 2 || tokens.size(1) != m.config.context_length || tokens.size(0) == 0) {
    std::ostringstream s;
    s << tokens.sizes();
    invalid_argument("text encoder: tokens must be [B, {}], got {}", m.config.context_length, s.str());
  }
  if (at::isFloatingType(tokens.scalar_type())) invalid_argument("text encoder: tokens must be integer ids");
  const at::Tensor ids = tokens.to(at::kLong);
  const int64_t lo = ids.min().item<int64_t>(), hi = ids.max().item<int64_t>();
  if (lo < 0 || hi >= m.config.vocab_size)
    invalid_argument("text encoder: token id {} is outside the vocabulary [0, {})", lo < 0 ? lo : hi,
                     m.config.vocab_size);
  at::Tensor x = at::embedding(m.token_embedding, ids) + m.positional_embedding;
  for (const auto& block : m.blocks) x = block(x, m.causal_mask, m.config.heads);
  return m.ln_final(x).to(at::kFloat);
}

}  // namespace a3d::diffusion
