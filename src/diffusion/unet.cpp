#include "diffusion/unet.h"

#include <algorithm>
#include <cmath>
#include <variant>
#include <vector>

#include "core/error.h"
#include "diffusion/layers.h"
#include "diffusion/shape.h"

namespace a3d::diffusion {

namespace {

struct ResBlock {
  GroupNorm in_norm;
  Conv2d in_conv;
  Linear emb_proj;
  GroupNorm out_norm;
  Conv2d out_conv;
  std::optional<Conv2d> skip;

  ResBlock(Weights& w, const std::string& p, int64_t in, int64_t out, int64_t emb_dim)
      : in_norm(GroupNorm::take(w, p + "in_layers.0.", in, 1e-5)),
        in_conv(Conv2d::take(w, p + "in_layers.2.", in, out, 3, 1, 1)),
        emb_proj(Linear::take(w, p + "emb_layers.1.", emb_dim, out)),
        out_norm(GroupNorm::take(w, p + "out_layers.0.", out, 1e-5)),
        out_conv(Conv2d::take(w, p + "out_layers.3.", out, out, 3, 1, 1)) {
    if (in != out) skip = Conv2d::take(w, p + "skip_connection.", in, out, 1);
  }

  // emb_silu = silu(emb), shared by every ResBlock of the forward.
  at::Tensor operator()(const at::Tensor& x, const at::Tensor& emb_silu) const {
    at::Tensor h = in_conv(in_norm.silu(x));
    h.add_(emb_proj(emb_silu).unsqueeze(-1).unsqueeze(-1));
    h = out_conv(out_norm.silu(h));
    return skip ? h.add_((*skip)(x)) : h.add_(x);
  }
};

struct ForwardState {
  const SelfAttentionHook* hook = nullptr;
  const AttentionOptions* options = nullptr;
  int64_t num_frames = 1;
  int layer = 0;  // attn1 calls so far in this forward
};

// Images × latent pixels per hook-less UNet pass: 16 images at 32² latents (two 8-view frames).
constexpr int64_t kLatentPixelsPerPass = 16 * 32 * 32;

// [B, T, heads·d] → [B·heads, T, d] (batch index b·heads + h, channel h·d + e).
at::Tensor split_heads(const at::Tensor& x, int64_t heads) {
  const int64_t b = x.size(0), t = x.size(1), c = x.size(2);
  return x.view({b, t, heads, c / heads}).permute({0, 2, 1, 3}).reshape({b * heads, t, c / heads});
}

at::Tensor merge_heads(const at::Tensor& x, int64_t heads) {
  const int64_t bh = x.size(0), t = x.size(1), d = x.size(2);
  return x.view({bh / heads, heads, t, d}).permute({0, 2, 1, 3}).reshape({bh / heads, t, heads * d});
}

struct Attention {
  Linear to_q, to_k, to_v, to_out;
  int64_t heads = 1;
  double scale = 1.0;

  Attention(Weights& w, const std::string& p, int64_t dim, int64_t context_dim, int64_t heads_)
      : to_q(Linear::take(w, p + "to_q.", dim, dim, false)),
        to_k(Linear::take(w, p + "to_k.", context_dim, dim, false)),
        to_v(Linear::take(w, p + "to_v.", context_dim, dim, false)),
        to_out(Linear::take(w, p + "to_out.0.", dim, dim)),
        heads(heads_),
        scale(1.0 / std::sqrt(static_cast<double>(dim / heads_))) {}

  at::Tensor core(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                  const AttentionOptions& options) const {
    const int64_t chunk = options.query_chunk > 0
                              ? options.query_chunk
                              : choose_query_chunk(q.size(0), q.size(1), k.size(1), options.budget_bytes);
    return attention(q, k, v, scale, chunk);
  }

  // Self-attention over norm(hidden), hidden [G, F·L, C]; the hook may replace the core or the
  // whole call (RSActrl's straightforward form re-projects per view).
  at::Tensor self(const at::Tensor& hidden, const LayerNorm& norm, ForwardState& state,
                  int64_t tokens_per_view) const {
    SelfAttentionSite site;
    site.layer = state.layer++;
    site.num_frames = state.num_frames;
    site.tokens_per_view = tokens_per_view;
    site.heads = heads;
    site.query_chunk = state.options->query_chunk > 0
                           ? state.options->query_chunk
                           : choose_query_chunk(hidden.size(0) * heads, hidden.size(1), hidden.size(1),
                                                state.options->budget_bytes);
    if (state.hook != nullptr && state.hook->replaces_whole_call()) {
      SelfAttentionOps ops;
      ops.norm = [&](const at::Tensor& t) { return norm(t); };
      ops.query = [&](const at::Tensor& t) { return split_heads(to_q(t), heads); };
      ops.key = [&](const at::Tensor& t) { return split_heads(to_k(t), heads); };
      ops.value = [&](const at::Tensor& t) { return split_heads(to_v(t), heads); };
      ops.output = [&](const at::Tensor& o) { return to_out(merge_heads(o, heads)); };
      at::Tensor out = state.hook->call(hidden, ops, site);
      if (!out.sizes().equals(hidden.sizes()))
        invalid_argument("self-attention hook at layer {} returned shape {}, expected {}", site.layer,
                         shape_of(out), shape_of(hidden));
      return out;
    }
    const at::Tensor x = norm(hidden);
    at::Tensor q = split_heads(to_q(x), heads);
    at::Tensor k = split_heads(to_k(x), heads);
    at::Tensor v = split_heads(to_v(x), heads);
    at::Tensor o;
    if (state.hook != nullptr && *state.hook) {
      o = (*state.hook)(q, k, v, site);
      if (!o.sizes().equals(q.sizes()))
        invalid_argument("self-attention hook at layer {} returned shape {}, expected {}", site.layer,
                         shape_of(o), shape_of(q));
    } else {
      o = attention(q, k, v, scale, site.query_chunk);
    }
    return to_out(merge_heads(o, heads));
  }

  at::Tensor cross(const at::Tensor& x, const at::Tensor& context, const AttentionOptions& options) const {
    at::Tensor q = split_heads(to_q(x), heads);
    at::Tensor k = split_heads(to_k(context), heads);
    at::Tensor v = split_heads(to_v(context), heads);
    return to_out(merge_heads(core(q, k, v, options), heads));
  }
};

struct TransformerBlock3D {
  LayerNorm norm1, norm2, norm3;
  Attention attn1, attn2;
  Linear ff_proj, ff_out;

  TransformerBlock3D(Weights& w, const std::string& p, int64_t dim, int64_t context_dim, int64_t heads)
      : norm1(LayerNorm::take(w, p + "norm1.", dim)),
        norm2(LayerNorm::take(w, p + "norm2.", dim)),
        norm3(LayerNorm::take(w, p + "norm3.", dim)),
        attn1(w, p + "attn1.", dim, dim, heads),
        attn2(w, p + "attn2.", dim, context_dim, heads),
        ff_proj(Linear::take(w, p + "ff.net.0.proj.", dim, 8 * dim)),
        ff_out(Linear::take(w, p + "ff.net.2.", 4 * dim, dim)) {}

  // x [N, L, C] with N = G·F; self-attention runs over the F·L tokens of each group.
  at::Tensor operator()(at::Tensor x, const at::Tensor& context, ForwardState& state) const {
    const int64_t n = x.size(0), l = x.size(1), c = x.size(2), f = state.num_frames;
    at::Tensor grouped = x.view({n / f, f * l, c});
    x = attn1.self(grouped, norm1, state, l).add_(grouped).view({n, l, c});
    x = attn2.cross(norm2(x), context, *state.options).add_(x);
    at::Tensor projected = ff_proj(norm3(x));
    at::Tensor value = projected.narrow(-1, 0, 4 * c);
    at::Tensor gate = projected.narrow(-1, 4 * c, 4 * c);
    at::Tensor gated = at::gelu(gate);
    return ff_out(gated.mul_(value)).add_(x);
  }
};

struct SpatialTransformer3D {
  GroupNorm norm;
  Linear proj_in, proj_out;
  std::vector<TransformerBlock3D> blocks;

  SpatialTransformer3D(Weights& w, const std::string& p, int64_t dim, int64_t context_dim, int64_t heads,
                       int64_t depth)
      : norm(GroupNorm::take(w, p + "norm.", dim, 1e-6)), proj_in(Linear::take(w, p + "proj_in.", dim, dim)) {
    for (int64_t i = 0; i < depth; ++i)
      blocks.emplace_back(w, p + "transformer_blocks." + std::to_string(i) + ".", dim, context_dim, heads);
    proj_out = Linear::take(w, p + "proj_out.", dim, dim);
  }

  at::Tensor operator()(const at::Tensor& x, const at::Tensor& context, ForwardState& state) const {
    const int64_t n = x.size(0), c = x.size(1), hgt = x.size(2), wid = x.size(3);
    at::Tensor h = norm(x).permute({0, 2, 3, 1}).reshape({n, hgt * wid, c});
    h = proj_in(h);
    for (const auto& block : blocks) h = block(h, context, state);
    h = proj_out(h);
    // Activations are channels-last, so both permutes around the transformer are views.
    return h.view({n, hgt, wid, c}).permute({0, 3, 1, 2}).add(x).contiguous(at::MemoryFormat::ChannelsLast);
  }
};

struct Downsample {
  Conv2d op;
  at::Tensor operator()(const at::Tensor& x) const { return op(x); }
};

struct Upsample {
  Conv2d conv;
  at::Tensor operator()(const at::Tensor& x) const {
    return conv(at::upsample_nearest2d(x, {x.size(2) * 2, x.size(3) * 2}));
  }
};

using Layer = std::variant<Conv2d, ResBlock, SpatialTransformer3D, Downsample, Upsample>;
using Block = std::vector<Layer>;

at::Tensor run_block(const Block& block, at::Tensor h, const at::Tensor& emb_silu, const at::Tensor& context,
                     ForwardState& state) {
  for (const Layer& layer : block) {
    h = std::visit(
        [&](const auto& l) -> at::Tensor {
          using T = std::decay_t<decltype(l)>;
          if constexpr (std::is_same_v<T, ResBlock>) return l(h, emb_silu);
          else if constexpr (std::is_same_v<T, SpatialTransformer3D>) return l(h, context, state);
          else return l(h);
        },
        layer);
  }
  return h;
}

}  // namespace

at::Tensor timestep_embedding(const at::Tensor& timesteps, int64_t dim, double max_period) {
  if (timesteps.dim() != 1) invalid_argument("timestep_embedding: timesteps must be 1-D, got {}", shape_of(timesteps));
  const int64_t half = dim / 2;
  const at::Tensor freqs = at::arange(0, half, at::TensorOptions().dtype(at::kFloat))
                               .mul(-std::log(max_period))
                               .div(static_cast<double>(half))
                               .exp();
  const at::Tensor args = timesteps.to(at::kFloat).unsqueeze(1) * freqs.unsqueeze(0);
  at::Tensor emb = at::cat({at::cos(args), at::sin(args)}, 1);
  if (dim % 2 == 1) emb = at::cat({emb, at::zeros({emb.size(0), 1}, emb.options())}, 1);
  return emb;
}

int64_t choose_query_chunk(int64_t rows, int64_t queries, int64_t keys, int64_t budget_bytes) {
  // Scores and their softmax exist at the same time: two float matrices per chunk.
  const int64_t per_query = std::max<int64_t>(1, 2 * rows * keys * static_cast<int64_t>(sizeof(float)));
  return std::clamp<int64_t>(budget_bytes / per_query, 1, std::max<int64_t>(queries, 1));
}

struct MultiViewUNet::Impl {
  UNetConfig config;
  AttentionOptions options;
  Linear time_embed0, time_embed2;
  std::optional<Linear> camera_embed0, camera_embed2;
  std::vector<Block> input_blocks;
  Block middle_block;
  std::vector<Block> output_blocks;
  GroupNorm out_norm;
  Conv2d out_conv;
  int self_attention_layers = 0;
};

MultiViewUNet::MultiViewUNet(const UNetConfig& c, Weights& w, const std::string& p) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.config = c;
  const int64_t mc = c.model_channels, emb_dim = c.time_embed_dim();
  m.time_embed0 = Linear::take(w, p + "time_embed.0.", mc, emb_dim);
  m.time_embed2 = Linear::take(w, p + "time_embed.2.", emb_dim, emb_dim);
  if (c.camera_dim > 0) {
    m.camera_embed0 = Linear::take(w, p + "camera_embed.0.", c.camera_dim, emb_dim);
    m.camera_embed2 = Linear::take(w, p + "camera_embed.2.", emb_dim, emb_dim);
  }
  auto has_attention = [&](int64_t ds) {
    return std::find(c.attention_resolutions.begin(), c.attention_resolutions.end(), ds) !=
           c.attention_resolutions.end();
  };
  auto transformer = [&](const std::string& prefix, int64_t ch) {
    m.self_attention_layers += static_cast<int>(c.transformer_depth);
    return SpatialTransformer3D(w, prefix, ch, c.context_dim, c.heads_for(ch), c.transformer_depth);
  };

  // The generic construction rule (docs/diffusion.md, "UNet blocks").
  std::vector<int64_t> skip_channels{mc};
  {
    Block b;
    b.emplace_back(Conv2d::take(w, p + "input_blocks.0.0.", c.in_channels, mc, 3, 1, 1));
    m.input_blocks.push_back(std::move(b));
  }
  int64_t ch = mc, ds = 1;
  const size_t levels = c.channel_mult.size();
  for (size_t level = 0; level < levels; ++level) {
    for (int64_t r = 0; r < c.num_res_blocks; ++r) {
      const std::string bp = p + "input_blocks." + std::to_string(m.input_blocks.size()) + ".";
      Block b;
      const int64_t out = c.channel_mult[level] * mc;
      b.emplace_back(ResBlock(w, bp + "0.", ch, out, emb_dim));
      ch = out;
      if (has_attention(ds)) b.emplace_back(transformer(bp + "1.", ch));
      m.input_blocks.push_back(std::move(b));
      skip_channels.push_back(ch);
    }
    if (level + 1 != levels) {
      const std::string bp = p + "input_blocks." + std::to_string(m.input_blocks.size()) + ".";
      Block b;
      b.emplace_back(Downsample{Conv2d::take(w, bp + "0.op.", ch, ch, 3, 2, 1)});
      m.input_blocks.push_back(std::move(b));
      skip_channels.push_back(ch);
      ds *= 2;
    }
  }
  m.middle_block.emplace_back(ResBlock(w, p + "middle_block.0.", ch, ch, emb_dim));
  m.middle_block.emplace_back(transformer(p + "middle_block.1.", ch));
  m.middle_block.emplace_back(ResBlock(w, p + "middle_block.2.", ch, ch, emb_dim));
  for (size_t level = levels; level-- > 0;) {
    for (int64_t i = 0; i <= c.num_res_blocks; ++i) {
      const std::string bp = p + "output_blocks." + std::to_string(m.output_blocks.size()) + ".";
      Block b;
      const int64_t skip = skip_channels.back();
      skip_channels.pop_back();
      const int64_t out = c.channel_mult[level] * mc;
      b.emplace_back(ResBlock(w, bp + "0.", ch + skip, out, emb_dim));
      ch = out;
      if (has_attention(ds)) b.emplace_back(transformer(bp + "1.", ch));
      if (level > 0 && i == c.num_res_blocks) {
        b.emplace_back(Upsample{Conv2d::take(w, bp + std::to_string(b.size()) + ".conv.", ch, ch, 3, 1, 1)});
        ds /= 2;
      }
      m.output_blocks.push_back(std::move(b));
    }
  }
  m.out_norm = GroupNorm::take(w, p + "out.0.", ch, 1e-5);
  m.out_conv = Conv2d::take(w, p + "out.2.", ch, c.out_channels, 3, 1, 1);
}

MultiViewUNet::~MultiViewUNet() = default;
MultiViewUNet::MultiViewUNet(MultiViewUNet&&) noexcept = default;
MultiViewUNet& MultiViewUNet::operator=(MultiViewUNet&&) noexcept = default;

const UNetConfig& MultiViewUNet::config() const { return impl_->config; }
int MultiViewUNet::num_self_attention_layers() const { return impl_->self_attention_layers; }
void MultiViewUNet::set_attention_options(const AttentionOptions& options) { impl_->options = options; }
const AttentionOptions& MultiViewUNet::attention_options() const { return impl_->options; }

at::Tensor MultiViewUNet::embedding(const at::Tensor& timesteps, const std::optional<at::Tensor>& camera) const {
  const Impl& m = *impl_;
  const at::ScalarType dtype = m.time_embed0.weight.scalar_type();
  at::Tensor emb =
      m.time_embed2(at::silu(m.time_embed0(timestep_embedding(timesteps, m.config.model_channels).to(dtype))));
  if (camera) {
    if (!m.camera_embed0) invalid_argument("unet: a camera was given but this model has no camera embedding");
    emb = emb + (*m.camera_embed2)(at::silu((*m.camera_embed0)(camera->to(m.camera_embed0->weight.scalar_type()))));
  }
  return emb;
}

int MultiViewUNet::num_output_blocks() const { return static_cast<int>(impl_->output_blocks.size()); }

at::Tensor MultiViewUNet::forward(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                                  const std::optional<at::Tensor>& camera, int64_t num_frames,
                                  const SelfAttentionHook& hook, const CancellationToken* cancel) const {
  std::vector<at::Tensor> none;
  return forward_features(x, timesteps, context, camera, num_frames, {}, none, hook, cancel);
}

at::Tensor MultiViewUNet::forward_features(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                                           const std::optional<at::Tensor>& camera, int64_t num_frames,
                                           const std::vector<int>& feature_blocks, std::vector<at::Tensor>& features,
                                           const SelfAttentionHook& hook, const CancellationToken* cancel) const {
  return run(x, timesteps, context, camera, num_frames, feature_blocks, features, hook, cancel, false);
}

std::vector<at::Tensor> MultiViewUNet::decoder_features(const at::Tensor& x, const at::Tensor& timesteps,
                                                        const at::Tensor& context,
                                                        const std::optional<at::Tensor>& camera, int64_t num_frames,
                                                        const std::vector<int>& feature_blocks,
                                                        const CancellationToken* cancel) const {
  if (feature_blocks.empty()) invalid_argument("unet: decoder_features needs at least one feature block");
  std::vector<at::Tensor> features;
  run(x, timesteps, context, camera, num_frames, feature_blocks, features, nullptr, cancel, true);
  return features;
}

at::Tensor MultiViewUNet::run(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                              const std::optional<at::Tensor>& camera, int64_t num_frames,
                              const std::vector<int>& feature_blocks, std::vector<at::Tensor>& features,
                              const SelfAttentionHook& hook, const CancellationToken* cancel,
                              bool stop_after_features) const {
  const Impl& m = *impl_;
  for (const int k : feature_blocks)
    if (k < 0 || k >= num_output_blocks())
      invalid_argument("unet: feature block {} is not an output block (0..{})", k, num_output_blocks() - 1);
  features.assign(feature_blocks.size(), at::Tensor());
  const int last_feature_block =
      feature_blocks.empty() ? -1 : *std::max_element(feature_blocks.begin(), feature_blocks.end());
  const UNetConfig& c = m.config;
  if (x.dim() != 4 || x.size(1) != c.in_channels)
    invalid_argument("unet: x must be [N, {}, H, W], got {}", c.in_channels, shape_of(x));
  const int64_t n = x.size(0);
  if (n == 0) invalid_argument("unet: empty batch");
  if (num_frames < 1 || n % num_frames != 0)
    invalid_argument("unet: num_frames {} does not divide the batch {}", num_frames, n);
  const int64_t factor = int64_t{1} << (c.channel_mult.size() - 1);
  if (x.size(2) % factor != 0 || x.size(3) % factor != 0)
    invalid_argument("unet: latent size {}x{} is not divisible by {}", x.size(2), x.size(3), factor);
  if (timesteps.dim() != 1 || timesteps.size(0) != n)
    invalid_argument("unet: timesteps must be [{}], got {}", n, shape_of(timesteps));
  if (context.dim() != 3 || context.size(0) != n || context.size(2) != c.context_dim)
    invalid_argument("unet: context must be [{}, T, {}], got {}", n, c.context_dim, shape_of(context));
  if (camera && (camera->dim() != 2 || camera->size(0) != n || camera->size(1) != c.camera_dim))
    invalid_argument("unet: camera must be [{}, {}], got {}", n, c.camera_dim, shape_of(*camera));
  if (!at::isfinite(x).all().item<bool>()) invalid_argument("unet: x contains NaN or Inf");

  // Without a hook, frames (groups of num_frames views) never see each other, so a large batch
  // runs as several passes of a few frames: same result, and activations that stay in the tensor
  // cache instead of streaming through DRAM (f32 here, per frame of 8 views: 9.6 s at batch 16 vs
  // 11.2 s at batch 32; benchmarks/diffusion/REPORT.md). A hook may couple frames (RSActrl does).
  const int64_t frames = n / num_frames;
  const int64_t frames_per_pass =
      std::max<int64_t>(1, kLatentPixelsPerPass / (num_frames * x.size(2) * x.size(3)));
  if (!hook && frames > frames_per_pass) {
    std::vector<at::Tensor> eps;
    std::vector<std::vector<at::Tensor>> pass_features(feature_blocks.size());
    for (int64_t first = 0; first < frames; first += frames_per_pass) {
      const int64_t start = first * num_frames, len = std::min(frames_per_pass, frames - first) * num_frames;
      auto part = [&](const at::Tensor& t) { return t.narrow(0, start, len); };
      std::vector<at::Tensor> part_features;
      std::optional<at::Tensor> part_camera;
      if (camera) part_camera = part(*camera);
      eps.push_back(run(part(x), part(timesteps), part(context), part_camera, num_frames, feature_blocks,
                        part_features, hook, cancel, stop_after_features));
      for (size_t i = 0; i < feature_blocks.size(); ++i) pass_features[i].push_back(part_features[i]);
    }
    for (size_t i = 0; i < feature_blocks.size(); ++i) features[i] = at::cat(pass_features[i], 0);
    return stop_after_features ? at::Tensor() : at::cat(eps, 0);
  }

  const at::ScalarType dtype = m.out_conv.weight.scalar_type();
  ForwardState state;
  state.hook = &hook;
  state.options = &m.options;
  state.num_frames = num_frames;
  const at::Tensor emb_silu = at::silu(embedding(timesteps, camera));
  const at::Tensor ctx = context.to(dtype).contiguous();

  auto poll = [&](const char* where) {
    if (cancel != nullptr) cancel->throw_if_cancelled(where);
  };
  std::vector<at::Tensor> skips;
  // Channels-last end to end: oneDNN's direct convolutions are about twice as fast on NHWC here
  // (benchmarks/diffusion/REPORT.md), and GroupNorm, cat and upsampling keep the layout.
  at::Tensor h = x.to(dtype).contiguous(at::MemoryFormat::ChannelsLast);
  for (const Block& b : m.input_blocks) {
    poll("unet input block");
    h = run_block(b, h, emb_silu, ctx, state);
    skips.push_back(h);
  }
  poll("unet middle block");
  h = run_block(m.middle_block, h, emb_silu, ctx, state);
  for (size_t k = 0; k < m.output_blocks.size(); ++k) {
    poll("unet output block");
    h = at::cat({h, skips.back()}, 1);
    skips.pop_back();
    h = run_block(m.output_blocks[k], h, emb_silu, ctx, state);
    for (size_t i = 0; i < feature_blocks.size(); ++i)
      if (feature_blocks[i] == static_cast<int>(k)) features[i] = h.to(at::kFloat).contiguous();
    if (stop_after_features && static_cast<int>(k) == last_feature_block) return at::Tensor();
  }
  return m.out_conv(m.out_norm.silu(h)).to(at::kFloat).contiguous();
}

}  // namespace a3d::diffusion
