#include "diffusion/vae.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>

#include "core/error.h"
#include "diffusion/attention.h"
#include "diffusion/layers.h"
#include "diffusion/shape.h"

namespace a3d::diffusion {

namespace {

constexpr double kEps = 1e-6;  // every VAE GroupNorm

struct ResnetBlock {
  GroupNorm norm1, norm2;
  Conv2d conv1, conv2;
  std::optional<Conv2d> nin_shortcut;

  ResnetBlock(Weights& w, const std::string& p, int64_t in, int64_t out)
      : norm1(GroupNorm::take(w, p + "norm1.", in, kEps)),
        norm2(GroupNorm::take(w, p + "norm2.", out, kEps)),
        conv1(Conv2d::take(w, p + "conv1.", in, out, 3, 1, 1)),
        conv2(Conv2d::take(w, p + "conv2.", out, out, 3, 1, 1)) {
    if (in != out) nin_shortcut = Conv2d::take(w, p + "nin_shortcut.", in, out, 1);
  }

  at::Tensor operator()(const at::Tensor& x) const {
    at::Tensor h = conv2(norm2.silu(conv1(norm1.silu(x))));
    return nin_shortcut ? h.add_((*nin_shortcut)(x)) : h.add_(x);
  }
};

// Single-head attention over the pixels of each image, with 1×1-conv projections.
struct AttnBlock {
  GroupNorm norm;
  Conv2d q, k, v, proj_out;

  AttnBlock(Weights& w, const std::string& p, int64_t c)
      : norm(GroupNorm::take(w, p + "norm.", c, kEps)),
        q(Conv2d::take(w, p + "q.", c, c, 1)),
        k(Conv2d::take(w, p + "k.", c, c, 1)),
        v(Conv2d::take(w, p + "v.", c, c, 1)),
        proj_out(Conv2d::take(w, p + "proj_out.", c, c, 1)) {}

  at::Tensor operator()(const at::Tensor& x) const {
    const int64_t n = x.size(0), c = x.size(1), hgt = x.size(2), wid = x.size(3);
    const at::Tensor h = norm(x);
    // Channels-last activations: NCHW → tokens [n, h·w, c] is a view.
    auto tokens = [&](const Conv2d& conv) { return conv(h).permute({0, 2, 3, 1}).reshape({n, hgt * wid, c}); };
    const at::Tensor qt = tokens(q), kt = tokens(k), vt = tokens(v);
    const int64_t rows = n, keys = hgt * wid;
    const int64_t chunk = std::clamp<int64_t>((int64_t{128} << 20) / std::max<int64_t>(1, 8 * rows * keys), 1, keys);
    const at::Tensor o = attention(qt, kt, vt, 1.0 / std::sqrt(static_cast<double>(c)), chunk);
    return proj_out(o.reshape({n, hgt, wid, c}).permute({0, 3, 1, 2})).add_(x);
  }
};

struct Stage {
  std::vector<ResnetBlock> blocks;
  std::vector<AttnBlock> attns;  // empty, or one per block
  std::optional<Conv2d> resample;
};

bool contains(const std::vector<int64_t>& v, int64_t x) { return std::find(v.begin(), v.end(), x) != v.end(); }

// Images go through the VAE in groups whose largest activation stays about this small. Batching
// all of them makes every activation hundreds of MB (8 × 256² decode: 268 MB per full-resolution
// tensor), which streams through DRAM and outgrows the tensor cache; one image at a time measured
// 2.28 s per image against 2.80 s in one batch of 8 (benchmarks/diffusion/REPORT.md).
constexpr int64_t kActivationBudgetBytes = int64_t{64} << 20;

// The largest activation of one image: at level l the blocks of level l and the resampling conv
// from the level beside it, at (H/2^l)·(W/2^l) pixels.
int64_t automatic_images_per_pass(const VaeConfig& c, int64_t height, int64_t width, int64_t element_bytes) {
  int64_t largest = 0;
  const size_t levels = c.ch_mult.size();
  for (size_t l = 0; l < levels; ++l) {
    const int64_t mult = std::max(c.ch_mult[l], c.ch_mult[std::min(l + 1, levels - 1)]);
    largest = std::max(largest, c.ch * mult * (height >> l) * (width >> l) * element_bytes);
  }
  return std::max<int64_t>(1, kActivationBudgetBytes / std::max<int64_t>(largest, 1));
}

// Runs `pass` over groups of images along dim 0 and concatenates the results.
template <typename Pass>
at::Tensor in_groups(const at::Tensor& x, int64_t group, Pass&& pass) {
  if (x.size(0) <= group) return pass(x);
  std::vector<at::Tensor> parts;
  for (int64_t start = 0; start < x.size(0); start += group)
    parts.push_back(pass(x.narrow(0, start, std::min(group, x.size(0) - start))));
  return at::cat(parts, 0);
}

}  // namespace

struct AutoencoderKL::Impl {
  VaeConfig config;
  bool with_encoder = true;
  // encoder
  Conv2d enc_conv_in;
  std::vector<Stage> down;
  std::optional<ResnetBlock> enc_mid1, enc_mid2;
  std::optional<AttnBlock> enc_attn;
  GroupNorm enc_norm_out;
  Conv2d enc_conv_out, quant_conv;
  // decoder
  Conv2d post_quant_conv, dec_conv_in;
  std::optional<ResnetBlock> dec_mid1, dec_mid2;
  std::optional<AttnBlock> dec_attn;
  std::vector<Stage> up;  // indexed by level, run from the last to 0
  GroupNorm dec_norm_out;
  Conv2d dec_conv_out;

  at::Tensor run_stage(const Stage& s, at::Tensor h) const {
    for (size_t i = 0; i < s.blocks.size(); ++i) {
      h = s.blocks[i](h);
      if (!s.attns.empty()) h = s.attns[i](h);
    }
    return h;
  }
};

AutoencoderKL::AutoencoderKL(const VaeConfig& c, Weights& w, bool with_encoder, const std::string& p)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.config = c;
  m.with_encoder = with_encoder;
  const size_t levels = c.ch_mult.size();
  if (with_encoder) {
    const std::string e = p + "encoder.";
    m.enc_conv_in = Conv2d::take(w, e + "conv_in.", c.in_channels, c.ch, 3, 1, 1);
    int64_t res = c.resolution, block_in = c.ch;
    for (size_t level = 0; level < levels; ++level) {
      Stage s;
      const std::string sp = e + "down." + std::to_string(level) + ".";
      const int64_t block_out = c.ch * c.ch_mult[level];
      for (int64_t b = 0; b < c.num_res_blocks; ++b) {
        s.blocks.emplace_back(w, sp + "block." + std::to_string(b) + ".", block_in, block_out);
        block_in = block_out;
        if (contains(c.attn_resolutions, res)) s.attns.emplace_back(w, sp + "attn." + std::to_string(b) + ".", block_in);
      }
      if (level + 1 != levels) {
        s.resample = Conv2d::take(w, sp + "downsample.conv.", block_in, block_in, 3, 2, 0);
        res /= 2;
      }
      m.down.push_back(std::move(s));
    }
    m.enc_mid1.emplace(w, e + "mid.block_1.", block_in, block_in);
    m.enc_attn.emplace(w, e + "mid.attn_1.", block_in);
    m.enc_mid2.emplace(w, e + "mid.block_2.", block_in, block_in);
    m.enc_norm_out = GroupNorm::take(w, e + "norm_out.", block_in, kEps);
    m.enc_conv_out = Conv2d::take(w, e + "conv_out.", block_in, 2 * c.z_channels, 3, 1, 1);
    m.quant_conv = Conv2d::take(w, p + "quant_conv.", 2 * c.z_channels, 2 * c.embed_dim, 1);
  }
  m.post_quant_conv = Conv2d::take(w, p + "post_quant_conv.", c.embed_dim, c.z_channels, 1);
  const std::string d = p + "decoder.";
  int64_t block_in = c.ch * c.ch_mult.back();
  int64_t res = c.resolution >> (levels - 1);
  m.dec_conv_in = Conv2d::take(w, d + "conv_in.", c.z_channels, block_in, 3, 1, 1);
  m.dec_mid1.emplace(w, d + "mid.block_1.", block_in, block_in);
  m.dec_attn.emplace(w, d + "mid.attn_1.", block_in);
  m.dec_mid2.emplace(w, d + "mid.block_2.", block_in, block_in);
  m.up.resize(levels);
  for (size_t level = levels; level-- > 0;) {
    Stage& s = m.up[level];
    const std::string sp = d + "up." + std::to_string(level) + ".";
    const int64_t block_out = c.ch * c.ch_mult[level];
    for (int64_t b = 0; b <= c.num_res_blocks; ++b) {
      s.blocks.emplace_back(w, sp + "block." + std::to_string(b) + ".", block_in, block_out);
      block_in = block_out;
      if (contains(c.attn_resolutions, res)) s.attns.emplace_back(w, sp + "attn." + std::to_string(b) + ".", block_in);
    }
    if (level != 0) {
      s.resample = Conv2d::take(w, sp + "upsample.conv.", block_in, block_in, 3, 1, 1);
      res *= 2;
    }
  }
  m.dec_norm_out = GroupNorm::take(w, d + "norm_out.", block_in, kEps);
  m.dec_conv_out = Conv2d::take(w, d + "conv_out.", block_in, c.out_ch, 3, 1, 1);
}

AutoencoderKL::~AutoencoderKL() = default;
AutoencoderKL::AutoencoderKL(AutoencoderKL&&) noexcept = default;
AutoencoderKL& AutoencoderKL::operator=(AutoencoderKL&&) noexcept = default;

int64_t AutoencoderKL::downsample_factor() const { return int64_t{1} << (impl_->config.ch_mult.size() - 1); }
bool AutoencoderKL::has_encoder() const { return impl_->with_encoder; }

VaePosterior AutoencoderKL::encode(const at::Tensor& image, int64_t images_per_pass) const {
  const Impl& m = *impl_;
  if (!m.with_encoder) invalid_argument("vae: this model was loaded without its encoder");
  const int64_t f = downsample_factor();
  if (image.dim() != 4 || image.size(1) != m.config.in_channels || image.size(0) == 0 || image.size(2) % f != 0 ||
      image.size(3) % f != 0)
    invalid_argument("vae encode: image must be [N, {}, H, W] with H, W divisible by {}, got {}", m.config.in_channels,
                     f, shape_of(image));
  if (!at::isfinite(image).all().item<bool>()) invalid_argument("vae encode: image contains NaN or Inf");
  const at::ScalarType dtype = m.enc_conv_in.weight.scalar_type();
  const int64_t group = images_per_pass > 0 ? images_per_pass
                                            : automatic_images_per_pass(m.config, image.size(2), image.size(3),
                                                                        at::elementSize(dtype));
  VaePosterior post;
  post.moments = in_groups(image, group, [&](const at::Tensor& images) {
    // Channels-last end to end, as in the UNet (oneDNN's fast layout).
    at::Tensor h = m.enc_conv_in(images.to(dtype).contiguous(at::MemoryFormat::ChannelsLast));
    for (const Stage& s : m.down) {
      h = m.run_stage(s, h);
      // Asymmetric padding (right and bottom by one), then a stride-2 conv without padding.
      if (s.resample) h = (*s.resample)(at::constant_pad_nd(h, {0, 1, 0, 1}, 0.0));
    }
    h = (*m.enc_mid2)((*m.enc_attn)((*m.enc_mid1)(h)));
    h = m.enc_conv_out(m.enc_norm_out.silu(h));
    return m.quant_conv(h).to(at::kFloat).contiguous();
  });
  const int64_t e = m.config.embed_dim;
  post.mean = post.moments.narrow(1, 0, e).contiguous();
  post.logvar = post.moments.narrow(1, e, e).clamp(-30.0, 20.0);
  post.std = at::exp(post.logvar * 0.5);
  return post;
}

at::Tensor AutoencoderKL::decode(const at::Tensor& z, int64_t images_per_pass) const {
  const Impl& m = *impl_;
  if (z.dim() != 4 || z.size(1) != m.config.embed_dim || z.size(0) == 0)
    invalid_argument("vae decode: z must be [N, {}, h, w], got {}", m.config.embed_dim, shape_of(z));
  if (!at::isfinite(z).all().item<bool>()) invalid_argument("vae decode: z contains NaN or Inf");
  const at::ScalarType dtype = m.post_quant_conv.weight.scalar_type();
  const int64_t f = downsample_factor();
  const int64_t group = images_per_pass > 0 ? images_per_pass
                                            : automatic_images_per_pass(m.config, z.size(2) * f, z.size(3) * f,
                                                                        at::elementSize(dtype));
  return in_groups(z, group, [&](const at::Tensor& latents) {
    at::Tensor h = m.dec_conv_in(m.post_quant_conv(latents.to(dtype).contiguous(at::MemoryFormat::ChannelsLast)));
    h = (*m.dec_mid2)((*m.dec_attn)((*m.dec_mid1)(h)));
    for (size_t level = m.up.size(); level-- > 0;) {
      const Stage& s = m.up[level];
      h = m.run_stage(s, h);
      if (s.resample) h = (*s.resample)(at::upsample_nearest2d(h, {h.size(2) * 2, h.size(3) * 2}));
    }
    return m.dec_conv_out(m.dec_norm_out.silu(h)).to(at::kFloat).contiguous();
  });
}

}  // namespace a3d::diffusion
