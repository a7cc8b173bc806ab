// Full-size MVDream modules on seeded random weights, f32, against the machine's sgemm peak
// measured in the same process:
//   bench_diffusion --case unet --batch 32 [--frames 8] [--threads 2] [--repeat 1]
//   bench_diffusion --case vae-encode|vae-decode --batch 8 [--size 256]
//   bench_diffusion --case text --batch 2
//   bench_diffusion --case sgemm
//   bench_diffusion --case micro          (f32 vs bf16 conv / matmul kernels of the issue)
//   bench_diffusion --case accuracy-unet|accuracy-vae|accuracy-text --batch N   (bf16 vs f32 error)
//   bench_diffusion --case accuracy-ddim --batch V [--steps 10]   (V views, CFG 7.5, then decode)
//   any case: --precision f32|bf16|auto   (default f32)
//   any case: --profile trace.json   (libtorch's op profiler around the measured runs; a Chrome
//             trace, summarised by benchmarks/diffusion/profile_summary.py)
// Prints one line per measurement: seconds, GFLOP (counted analytically from the config), GFLOP/s,
// % of sgemm peak, peak RSS.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <ATen/ATen.h>
#include <ATen/Context.h>
#include <ATen/Parallel.h>
#include <torch/csrc/autograd/profiler_legacy.h>

#include "core/clock.h"
#include "core/peak_rss.h"
#include "diffusion/config.h"
#include "diffusion/ddim.h"
#include "diffusion/model.h"
#include "diffusion/torch_threads.h"

namespace {

using namespace a3d::diffusion;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Square sgemm at a size typical of the UNet's big GEMMs; the best of several runs.
double sgemm_peak_gflops() {
  const int64_t n = 2048;
  const at::Tensor a = at::randn({n, n}), b = at::randn({n, n});
  at::Tensor c = at::empty({n, n});
  at::mm_out(c, a, b);
  double best = 0, best_cpu = 0;
  for (int i = 0; i < 5; ++i) {
    const auto t0 = Clock::now();
    const double c0 = a3d::process_cpu_seconds();
    at::mm_out(c, a, b);
    best = std::max(best, 2.0 * n * n * n / seconds_since(t0) / 1e9);
    best_cpu = std::max(best_cpu, 2.0 * n * n * n / ((a3d::process_cpu_seconds() - c0) / at::get_num_threads()) / 1e9);
  }
  std::printf("sgemm 2048^3: best %.1f GFLOP/s by wall time, %.1f GFLOP/s by CPU time / threads\n", best, best_cpu);
  return best;
}

// Analytic FLOP counts (multiply-add = 2) of convolutions, linears and attention matmuls.
struct Flops {
  double total = 0;
  void conv(int64_t n, int64_t cin, int64_t cout, int64_t k, int64_t hout, int64_t wout) {
    total += 2.0 * n * cin * cout * k * k * hout * wout;
  }
  void linear(int64_t tokens, int64_t in, int64_t out) { total += 2.0 * tokens * in * out; }
  void attention(int64_t batch, int64_t t, int64_t s, int64_t channels) { total += 4.0 * batch * t * s * channels; }
};

double unet_gflops(const UNetConfig& c, int64_t n, int64_t h, int64_t w, int64_t frames) {
  Flops f;
  const int64_t mc = c.model_channels, emb = c.time_embed_dim();
  f.linear(n, mc, emb);
  f.linear(n, emb, emb);
  if (c.camera_dim > 0) {
    f.linear(n, c.camera_dim, emb);
    f.linear(n, emb, emb);
  }
  auto res = [&](int64_t in, int64_t out, int64_t hh, int64_t ww) {
    f.conv(n, in, out, 3, hh, ww);
    f.conv(n, out, out, 3, hh, ww);
    f.linear(n, emb, out);
    if (in != out) f.conv(n, in, out, 1, hh, ww);
  };
  auto st = [&](int64_t ch, int64_t hh, int64_t ww) {
    const int64_t l = hh * ww, tokens = n * l;
    f.linear(tokens, ch, ch);  // proj_in
    for (int64_t d = 0; d < c.transformer_depth; ++d) {
      f.linear(tokens, ch, 3 * ch);  // q, k, v
      f.attention(n / frames, frames * l, frames * l, ch);
      f.linear(tokens, ch, ch);                 // to_out
      f.linear(tokens, ch, ch);                 // cross q
      f.linear(n * 77, c.context_dim, 2 * ch);  // cross k, v
      f.attention(n, l, 77, ch);
      f.linear(tokens, ch, ch);
      f.linear(tokens, ch, 8 * ch);
      f.linear(tokens, 4 * ch, ch);
    }
    f.linear(tokens, ch, ch);  // proj_out
  };
  auto attn_at = [&](int64_t ds) {
    return std::find(c.attention_resolutions.begin(), c.attention_resolutions.end(), ds) != c.attention_resolutions.end();
  };
  f.conv(n, c.in_channels, mc, 3, h, w);
  std::vector<int64_t> skips{mc};
  int64_t ch = mc, ds = 1, hh = h, ww = w;
  const size_t levels = c.channel_mult.size();
  for (size_t lv = 0; lv < levels; ++lv) {
    for (int64_t r = 0; r < c.num_res_blocks; ++r) {
      res(ch, c.channel_mult[lv] * mc, hh, ww);
      ch = c.channel_mult[lv] * mc;
      if (attn_at(ds)) st(ch, hh, ww);
      skips.push_back(ch);
    }
    if (lv + 1 != levels) {
      hh /= 2;
      ww /= 2;
      f.conv(n, ch, ch, 3, hh, ww);
      skips.push_back(ch);
      ds *= 2;
    }
  }
  res(ch, ch, hh, ww);
  st(ch, hh, ww);
  res(ch, ch, hh, ww);
  for (size_t lv = levels; lv-- > 0;) {
    for (int64_t i = 0; i <= c.num_res_blocks; ++i) {
      const int64_t skip = skips.back();
      skips.pop_back();
      res(ch + skip, c.channel_mult[lv] * mc, hh, ww);
      ch = c.channel_mult[lv] * mc;
      if (attn_at(ds)) st(ch, hh, ww);
      if (lv > 0 && i == c.num_res_blocks) {
        hh *= 2;
        ww *= 2;
        f.conv(n, ch, ch, 3, hh, ww);
        ds /= 2;
      }
    }
  }
  f.conv(n, ch, c.out_channels, 3, hh, ww);
  return f.total / 1e9;
}

double vae_gflops(const VaeConfig& c, int64_t n, int64_t size, bool encoder) {
  Flops f;
  auto res = [&](int64_t in, int64_t out, int64_t s) {
    f.conv(n, in, out, 3, s, s);
    f.conv(n, out, out, 3, s, s);
    if (in != out) f.conv(n, in, out, 1, s, s);
  };
  auto attn = [&](int64_t ch, int64_t s) {
    f.conv(n, ch, ch, 1, s, s);
    f.conv(n, ch, ch, 1, s, s);
    f.conv(n, ch, ch, 1, s, s);
    f.conv(n, ch, ch, 1, s, s);
    f.attention(n, s * s, s * s, ch);
  };
  const size_t levels = c.ch_mult.size();
  if (encoder) {
    int64_t s = size, ch = c.ch;
    f.conv(n, c.in_channels, c.ch, 3, s, s);
    for (size_t lv = 0; lv < levels; ++lv) {
      for (int64_t b = 0; b < c.num_res_blocks; ++b) {
        res(ch, c.ch * c.ch_mult[lv], s);
        ch = c.ch * c.ch_mult[lv];
      }
      if (lv + 1 != levels) {
        s /= 2;
        f.conv(n, ch, ch, 3, s, s);
      }
    }
    res(ch, ch, s);
    attn(ch, s);
    res(ch, ch, s);
    f.conv(n, ch, 2 * c.z_channels, 3, s, s);
    f.conv(n, 2 * c.z_channels, 2 * c.embed_dim, 1, s, s);
  } else {
    int64_t s = size >> (levels - 1), ch = c.ch * c.ch_mult.back();
    f.conv(n, c.embed_dim, c.z_channels, 1, s, s);
    f.conv(n, c.z_channels, ch, 3, s, s);
    res(ch, ch, s);
    attn(ch, s);
    res(ch, ch, s);
    for (size_t lv = levels; lv-- > 0;) {
      for (int64_t b = 0; b <= c.num_res_blocks; ++b) {
        res(ch, c.ch * c.ch_mult[lv], s);
        ch = c.ch * c.ch_mult[lv];
      }
      if (lv != 0) {
        s *= 2;
        f.conv(n, ch, ch, 3, s, s);
      }
    }
    f.conv(n, ch, c.out_ch, 3, s, s);
  }
  return f.total / 1e9;
}

double text_gflops(const TextConfig& c, int64_t b) {
  Flops f;
  const int64_t t = c.context_length, tokens = b * t, w = c.width;
  for (int64_t i = 0; i < c.layers_run(); ++i) {
    f.linear(tokens, w, 3 * w);
    f.attention(b, t, t, w);
    f.linear(tokens, w, w);
    f.linear(tokens, w, 4 * w);
    f.linear(tokens, 4 * w, w);
  }
  return f.total / 1e9;
}

// The quoted microbenchmarks: what this CPU gives in f32 vs bf16 for the UNet's typical
// conv and linear shapes (best of 5, GFLOP/s by wall time and by CPU time / threads).
void micro_kernels() {
  auto time_best = [](const char* name, double gflop, const std::function<void()>& op) {
    op();
    double best = 1e30, best_cpu = 1e30;
    for (int i = 0; i < 5; ++i) {
      const auto t0 = Clock::now();
      const double c0 = a3d::process_cpu_seconds();
      op();
      best = std::min(best, seconds_since(t0));
      best_cpu = std::min(best_cpu, (a3d::process_cpu_seconds() - c0) / at::get_num_threads());
    }
    std::printf("%-40s %8.1f GFLOP/s (wall)  %8.1f GFLOP/s (cpu/threads)\n", name, gflop / best, gflop / best_cpu);
    std::fflush(stdout);
  };
  const double conv_gflop = 2.0 * 16 * 320 * 320 * 9 * 32 * 32 / 1e9;
  for (const bool bf16 : {false, true}) {
    for (const bool channels_last : {false, true}) {
      if (bf16 && !channels_last) continue;
      const auto dtype = bf16 ? at::kBFloat16 : at::kFloat;
      const auto format = channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous;
      const at::Tensor x = at::randn({16, 320, 32, 32}).to(dtype).contiguous(format);
      const at::Tensor w = at::randn({320, 320, 3, 3}).mul(0.02).to(dtype).contiguous(format);
      const at::Tensor b = at::zeros({320}).to(dtype);
      const std::string name = std::string("conv3x3 320->320 32^2 b16 ") + (bf16 ? "bf16" : "f32") +
                               (channels_last ? " NHWC" : " NCHW");
      time_best(name.c_str(), conv_gflop, [&] { (void)at::conv2d(x, w, b, {1, 1}, {1, 1}); });
    }
  }
  const double mm_gflop = 2.0 * 8192 * 320 * 1280 / 1e9;
  for (const bool bf16 : {false, true}) {
    const auto dtype = bf16 ? at::kBFloat16 : at::kFloat;
    const at::Tensor a = at::randn({8192, 320}).to(dtype);
    const at::Tensor w = at::randn({1280, 320}).to(dtype);
    const at::Tensor bt = w.t().contiguous();
    time_best(bf16 ? "matmul 8192x320.320x1280 bf16" : "matmul 8192x320.320x1280 f32", mm_gflop,
              [&] { (void)at::matmul(a, bt); });
    time_best(bf16 ? "linear 8192x320 -> 1280 bf16" : "linear 8192x320 -> 1280 f32", mm_gflop,
              [&] { (void)at::linear(a, w); });
    // The same product as a 1x1 convolution over a channels-last view: oneDNN instead of BLAS.
    const at::Tensor x4 = a.view({1, 8192, 1, 320}).permute({0, 3, 1, 2});
    const at::Tensor w4 = w.view({1280, 320, 1, 1});
    time_best(bf16 ? "linear as 1x1 conv NHWC bf16" : "linear as 1x1 conv NHWC f32", mm_gflop,
              [&] { (void)at::conv2d(x4, w4); });
  }
  const int64_t n = 2048;
  for (const bool bf16 : {false, true}) {
    const auto dtype = bf16 ? at::kBFloat16 : at::kFloat;
    const at::Tensor a = at::randn({n, n}).to(dtype), b = at::randn({n, n}).to(dtype);
    time_best(bf16 ? "gemm 2048^3 bf16" : "sgemm 2048^3 f32", 2.0 * n * n * n / 1e9, [&] { (void)at::mm(a, b); });
  }
}

// bf16 against f32 on the same seeded random weights (the bf16 model is the f32 one rounded at
// load): relative L2 and max |diff| / max |f32| of one module call.
void print_error(const std::string& what, const at::Tensor& bf16, const at::Tensor& f32) {
  const at::Tensor a = bf16.to(at::kDouble), b = f32.to(at::kDouble);
  const double rel = (a - b).norm().item<double>() / b.norm().item<double>();
  const double max_rel = (a - b).abs().max().item<double>() / b.abs().max().item<double>();
  std::printf("accuracy %-24s bf16 vs f32: rel L2 %.4g, max |diff| / max |f32| %.4g\n", what.c_str(), rel, max_rel);
  std::fflush(stdout);
}

std::map<std::string, std::string> parse(int argc, char** argv) {
  std::map<std::string, std::string> o;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strncmp(argv[i], "--", 2) != 0) {
      std::fprintf(stderr, "bad option %s\n", argv[i]);
      std::exit(2);
    }
    o[argv[i] + 2] = argv[i + 1];
  }
  return o;
}

int64_t get(const std::map<std::string, std::string>& o, const std::string& k, int64_t fallback) {
  const auto it = o.find(k);
  return it == o.end() ? fallback : std::stoll(it->second);
}

void report(const std::string& name, double secs, double cpu, double gflop, double peak) {
  const double rate = gflop / secs;
  std::printf("%-26s wall %8.2f s  cpu %8.2f s  %9.1f GFLOP  %7.1f GFLOP/s  %5.1f %% of sgemm peak  peak RSS %.2f GB\n",
              name.c_str(), secs, cpu, gflop, rate, 100.0 * rate / peak, a3d::peak_rss_gb());
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  const auto o = parse(argc, argv);
  const std::string which = o.count("case") ? o.at("case") : "unet";
  a3d::ThreadSettings threads;
  threads.intra_op = static_cast<int>(get(o, "threads", 2));
  apply_torch_threads(threads);
  const int64_t batch = get(o, "batch", 8), repeat = get(o, "repeat", 1);
  if (which == "micro") {
    micro_kernels();
    return 0;
  }
  const double peak = sgemm_peak_gflops();
  std::printf("threads %d, mkldnn %s, sgemm 2048^3 peak %.1f GFLOP/s\n", at::get_num_threads(),
              at::hasMKLDNN() ? "yes" : "no", peak);
  if (which == "sgemm") return 0;

  const ModelConfig config = full_size_config();
  if (which == "accuracy-ddim") {
    // A whole short sampling run: bf16 errors of every step feed the next one, so this is the
    // number that says whether bf16 changes what a generation produces.
    at::NoGradGuard no_grad;
    ModelParts parts;
    parts.tokenizer = false;
    parts.text = false;
    parts.vae_encoder = false;
    const int64_t views = std::min<int64_t>(batch, 8), steps = get(o, "steps", 10);
    at::manual_seed(0);
    const at::Tensor x_T = at::randn({views, 4, 32, 32});
    const at::Tensor ctx = at::randn({1, 77, config.unet.context_dim}).expand({views, 77, config.unet.context_dim}).contiguous();
    const at::Tensor null_ctx = at::randn({1, 77, config.unet.context_dim}).expand({views, 77, config.unet.context_dim}).contiguous();
    const at::Tensor cam = at::randn({views, config.unet.camera_dim});
    std::vector<at::Tensor> latents, images;
    std::vector<double> seconds;
    for (const Precision p : {Precision::kF32, Precision::kBF16}) {
      parts.precision = p;
      const MvDreamModel model = MvDreamModel::random(config, 1234, parts);
      DdimOptions d;
      d.steps = static_cast<int>(steps);
      d.guidance = 7.5;
      const auto t0 = Clock::now();
      const DdimTrajectory run = ddim_sample(model.unet(), model.schedule(), x_T, Conditioning{ctx, cam, views},
                                             Conditioning{null_ctx, cam, views}, d);
      seconds.push_back(seconds_since(t0));
      latents.push_back(run.result);
      images.push_back(model.decode_latents(run.result));
      std::printf("ddim %s: %lld views, %lld steps, CFG 7.5: %.1f s (%.2f s per step)\n", to_string(p).c_str(),
                  static_cast<long long>(views), static_cast<long long>(steps), seconds.back(), seconds.back() / steps);
      std::fflush(stdout);
    }
    print_error("ddim final latent, " + std::to_string(steps) + " steps", latents[1], latents[0]);
    print_error("ddim decoded images", images[1], images[0]);
    const double mse = (images[1].clamp(-1, 1) - images[0].clamp(-1, 1)).pow(2).mean().item<double>() / 4.0;
    std::printf("accuracy ddim decoded PSNR (images in [0,1]) %.2f dB\n", 10.0 * std::log10(1.0 / mse));
    std::printf("peak RSS %.2f GB\n", a3d::peak_rss_gb());
    return 0;
  }
  if (which == "accuracy-unet" || which == "accuracy-vae" || which == "accuracy-text") {
    at::NoGradGuard no_grad;
    ModelParts parts;
    parts.tokenizer = false;
    parts.unet = which == "accuracy-unet";
    parts.vae_encoder = false;
    parts.vae_decoder = which == "accuracy-vae";
    parts.text = which == "accuracy-text";
    std::vector<at::Tensor> outputs;
    at::manual_seed(0);
    const at::Tensor x = at::randn({batch, 4, 32, 32}), ctx = at::randn({batch, 77, config.unet.context_dim});
    const at::Tensor cam = at::randn({batch, config.unet.camera_dim}), t = at::full({batch}, 501, at::kLong);
    const at::Tensor z = at::randn({batch, 4, 32, 32}), tokens = at::randint(0, 49406, {batch, 77}, at::kLong);
    for (const Precision p : {Precision::kF32, Precision::kBF16}) {
      parts.precision = p;
      // One model at a time keeps the peak at one model's weights.
      const MvDreamModel model = MvDreamModel::random(config, 1234, parts);
      if (parts.unet) outputs.push_back(model.unet().forward(x, t, ctx, cam, std::min<int64_t>(batch, 8)));
      if (parts.vae_decoder) outputs.push_back(model.vae().decode(z));
      if (parts.text) outputs.push_back(model.text().encode(tokens));
    }
    print_error(which.substr(9) + " batch " + std::to_string(batch), outputs[1], outputs[0]);
    if (parts.vae_decoder) {
      const double mse = (outputs[1].clamp(-1, 1) - outputs[0].clamp(-1, 1)).pow(2).mean().item<double>() / 4.0;
      std::printf("accuracy vae decode PSNR (images in [0,1]) %.2f dB\n", 10.0 * std::log10(1.0 / mse));
    }
    std::printf("peak RSS %.2f GB\n", a3d::peak_rss_gb());
    return 0;
  }
  ModelParts parts;
  parts.unet = which == "unet";
  parts.vae_encoder = which == "vae-encode";
  parts.vae_decoder = which == "vae-decode";
  parts.text = which == "text";
  parts.tokenizer = false;
  parts.precision = o.count("precision") ? parse_precision(o.at("precision")) : Precision::kF32;
  const auto t_load = Clock::now();
  MvDreamModel model = MvDreamModel::random(config, 1234, parts);
  std::printf("random %s weights (%s) in %.1f s, RSS %.2f GB\n", which.c_str(), to_string(model.precision()).c_str(),
              seconds_since(t_load), a3d::peak_rss_gb());
  at::manual_seed(0);
  at::NoGradGuard no_grad;

  std::optional<torch::autograd::profiler::RecordProfile> profile;
  if (o.count("profile")) profile.emplace(o.at("profile"));
  for (int64_t r = 0; r < repeat; ++r) {
    if (which == "unet") {
      const int64_t frames = get(o, "frames", 8), size = get(o, "size", 32);
      const at::Tensor x = at::randn({batch, 4, size, size});
      const at::Tensor t = at::full({batch}, 501, at::kLong);
      const at::Tensor ctx = at::randn({batch, 77, config.unet.context_dim});
      const at::Tensor cam = at::randn({batch, config.unet.camera_dim});
      const auto t0 = Clock::now();
      const double c0 = a3d::process_cpu_seconds();
      const at::Tensor eps = model.unet().forward(x, t, ctx, cam, frames);
      report("unet b" + std::to_string(batch) + " " + std::to_string(size) + "^2 F" + std::to_string(frames),
             seconds_since(t0), a3d::process_cpu_seconds() - c0, unet_gflops(config.unet, batch, size, size, frames), peak);
      if (!at::isfinite(eps).all().item<bool>()) std::printf("warning: non-finite output\n");
    } else if (which == "vae-encode" || which == "vae-decode") {
      const int64_t size = get(o, "size", 256);
      const bool enc = which == "vae-encode";
      const auto t0 = Clock::now();
      const double c0 = a3d::process_cpu_seconds();
      at::Tensor out;
      if (enc) out = model.vae().encode(at::rand({batch, 3, size, size}) * 2 - 1).mean;
      else out = model.vae().decode(at::randn({batch, 4, size / 8, size / 8}));
      report(which + " " + std::to_string(batch) + "x" + std::to_string(size) + "^2", seconds_since(t0),
             a3d::process_cpu_seconds() - c0, vae_gflops(config.vae, batch, size, enc), peak);
    } else if (which == "text") {
      const at::Tensor tokens = at::randint(0, 49406, {batch, 77}, at::kLong);
      const auto t0 = Clock::now();
      const double c0 = a3d::process_cpu_seconds();
      const at::Tensor ctx = model.text().encode(tokens);
      report("text " + std::to_string(batch) + " prompts", seconds_since(t0), a3d::process_cpu_seconds() - c0, text_gflops(config.text, batch), peak);
    } else {
      std::fprintf(stderr, "unknown case %s\n", which.c_str());
      return 2;
    }
  }
  return 0;
}
