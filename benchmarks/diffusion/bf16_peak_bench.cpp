// This CPU's bf16 limit, measured: the ceiling of a register-resident `vdpbf16ps` loop (and an f32
// FMA loop beside it), then oneDNN's own bf16 matmul and convolution at the shapes the MVDream UNet
// (batch 32 with 8 frames per attention group, as `bench_diffusion --case unet --batch 32` runs
// it) and the VAE decoder run. Every oneDNN line says which fraction of the ceiling the library's
// best kernel reaches on that shape, so a whole-model rate can be read against what is reachable.
//   bench_bf16_peak [--threads 1,2] [--repeat 5] [--sample-seconds 0.2]
//                   [--only peak,linear,attention,conv,vae]
// One line per case: threads, case, shape, best time of --repeat samples, GFLOP/s, % of the
// vdpbf16ps ceiling at the same thread count, CPU share, and the oneDNN implementation that ran.
// Threads are OpenMP threads: Debian's oneDNN 2.6 is built on the OpenMP runtime (libgomp), so
// omp_set_num_threads before a primitive is created sets the threads it is built for and runs on.
// No libtorch: only oneDNN, so the figures are the library's, with no framework in between.
#include <immintrin.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include <oneapi/dnnl/dnnl.hpp>

#include "core/clock.h"
#include "core/error.h"
#include "tools/args.h"

namespace {

using dnnl::memory;
using Dims = memory::dims;
using Tag = memory::format_tag;
using Type = memory::data_type;

// ---------------------------------------------------------------------------------------------
// The ceiling: independent accumulators, kept in zmm registers (the loop touches no memory), so
// only the issue rate of the instruction bounds it. The accumulator count must cover latency ×
// issue width; several counts are measured so that one too small shows as such.

// One vdpbf16ps on 512 bits: 16 f32 lanes, each adds two bf16 products: 64 flop.
constexpr double kFlopPerDpbf16 = 64;
// One vfmadd on 512 bits: 16 lanes × (multiply + add).
constexpr double kFlopPerFma = 32;

// The accumulators' total, so that the loop's results are used. (Not _mm512_reduce_add_ps: GCC 12's
// header trips its own -Wuninitialized there.)
__attribute__((target("avx512f"))) float sum_lanes(const __m512* acc, int count) {
  __m512 sum = acc[0];
  for (int i = 1; i < count; ++i) sum = _mm512_add_ps(sum, acc[i]);
  alignas(64) float lanes[16];
  _mm512_store_ps(lanes, sum);
  float total = 0;
  for (const float lane : lanes) total += lane;
  return total;
}

template <int kAccumulators>
__attribute__((target("avx512bf16,avx512f"))) float dpbf16_loop(int64_t iterations, float seed) {
  const __m512 x = _mm512_set1_ps(seed);
  const __m512bh a = _mm512_cvtne2ps_pbh(x, x);
  const __m512bh b = _mm512_cvtne2ps_pbh(_mm512_set1_ps(seed * 0.5f), x);
  __m512 acc[kAccumulators];
  for (int i = 0; i < kAccumulators; ++i) acc[i] = _mm512_set1_ps(static_cast<float>(i) * seed);
  for (int64_t it = 0; it < iterations; ++it) {
#pragma GCC unroll 32
    for (int i = 0; i < kAccumulators; ++i) acc[i] = _mm512_dpbf16_ps(acc[i], a, b);
  }
  return sum_lanes(acc, kAccumulators);
}

template <int kAccumulators>
__attribute__((target("avx512f"))) float fma_loop(int64_t iterations, float seed) {
  const __m512 a = _mm512_set1_ps(1.0f - seed), b = _mm512_set1_ps(seed);
  __m512 acc[kAccumulators];
  for (int i = 0; i < kAccumulators; ++i) acc[i] = _mm512_set1_ps(static_cast<float>(i) * seed);
  for (int64_t it = 0; it < iterations; ++it) {
#pragma GCC unroll 32
    for (int i = 0; i < kAccumulators; ++i) acc[i] = _mm512_fmadd_ps(acc[i], a, b);
  }
  return sum_lanes(acc, kAccumulators);
}

struct Loop {
  std::string name;
  int accumulators;
  double flop_per_iteration;  // per thread
  float (*run)(int64_t, float);
};

// Written by every timed loop so that no result is dead code.
volatile float g_sink = 0;

// The best of the timed samples, and the process CPU time they took over wall time × threads: on a
// machine shared with other sessions (the kernel's autogroups split the cores between sessions
// whatever their nice), a share well below 1 for the loops says the threads did not have the
// cores to themselves, and the line is no ceiling.
struct Timing {
  double best_seconds = 1e300;
  double cpu_share = 0;
};

// Times `repeat` samples of `sample` (which returns its wall seconds).
template <typename Sample>
Timing time_samples(int repeat, int threads, Sample&& sample) {
  Timing t;
  double wall = 0;
  const double cpu0 = a3d::process_cpu_seconds();
  for (int r = 0; r < repeat; ++r) {
    const double seconds = sample();
    wall += seconds;
    t.best_seconds = std::min(t.best_seconds, seconds);
  }
  t.cpu_share = (a3d::process_cpu_seconds() - cpu0) / (wall * threads);
  return t;
}

// Wall seconds of `iterations` of the loop on each of `threads` OpenMP threads at once.
double time_loop(const Loop& loop, int threads, int64_t iterations) {
  const double t0 = a3d::wall_seconds();
  float total = 0;
#pragma omp parallel num_threads(threads) reduction(+ : total)
  total += loop.run(iterations, 1e-3f * static_cast<float>(omp_get_thread_num() + 1));
  const double seconds = a3d::wall_seconds() - t0;
  g_sink = total;
  return seconds;
}

// Best GFLOP/s of `repeat` samples of about `sample_seconds` each, and the CPU share.
std::pair<double, double> loop_gflops(const Loop& loop, int threads, int repeat, double sample_seconds) {
  int64_t iterations = 1 << 16;
  // Grow until one run is long enough to time, then size the samples from it.
  double seconds = time_loop(loop, threads, iterations);
  while (seconds < 0.02) {
    iterations *= 4;
    seconds = time_loop(loop, threads, iterations);
  }
  iterations = std::max<int64_t>(1, static_cast<int64_t>(static_cast<double>(iterations) * sample_seconds / seconds));
  const Timing t = time_samples(repeat, threads, [&] { return time_loop(loop, threads, iterations); });
  return {loop.flop_per_iteration * static_cast<double>(iterations) * threads / t.best_seconds / 1e9, t.cpu_share};
}

// ---------------------------------------------------------------------------------------------
// oneDNN cases. Weights (and, where the layout is left to oneDNN, activations) are reordered into
// the primitive's chosen layout once, outside the timing, as a model that packs at load would.

struct Prepared {
  dnnl::primitive primitive;
  std::unordered_map<int, memory> args;
  std::string impl;
};

struct Case {
  std::string group;  // what --only selects: linear, attention, conv, vae
  std::string name;   // where the UNet or VAE runs the shape
  std::string shape;
  double gflop;  // nominal: every multiply-add of the textbook formula, as the reports count them
  std::function<Prepared(const dnnl::engine&, dnnl::stream&)> prepare;
  std::string note = {};  // printed after the implementation
};

Tag plain_tag(size_t rank) {
  switch (rank) {
    case 2: return Tag::ab;
    case 4: return Tag::abcd;
    default: a3d::fail(a3d::ErrorCode::kInternal, "no plain layout for rank {}", rank);
  }
}

// A memory of `target`'s layout and type holding uniform random values in [-1, 1): f32 values
// written in a plain layout and converted by a oneDNN reorder, which handles every blocked layout.
memory random_memory(const memory::desc& target, const dnnl::engine& engine, dnnl::stream& stream, uint32_t seed) {
  const Dims dims = target.dims();
  const memory::desc plain(dims, Type::f32, plain_tag(dims.size()));
  memory source(plain, engine);
  float* values = static_cast<float*>(source.get_data_handle());
  const size_t count = plain.get_size() / sizeof(float);
  std::mt19937 generator(seed);
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  for (size_t i = 0; i < count; ++i) values[i] = uniform(generator);
  memory result(target, engine);
  dnnl::reorder(source, result).execute(stream, source, result);
  stream.wait();
  return result;
}

// src [m, k] row-major bf16 × weights [k, n] in oneDNN's preferred layout → dst [m, n] bf16, f32
// accumulation: a linear of the UNet (bias left out: it is a post-op, not the product).
Case linear_case(const std::string& name, int64_t m, int64_t k, int64_t n) {
  std::ostringstream shape;
  shape << m << "x" << k << " -> " << n;
  return {"linear", name, shape.str(), 2.0 * static_cast<double>(m * k * n) / 1e9,
          [=](const dnnl::engine& engine, dnnl::stream& stream) {
            const memory::desc src({m, k}, Type::bf16, Tag::ab), weights({k, n}, Type::bf16, Tag::any),
                dst({m, n}, Type::bf16, Tag::ab);
            const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(src, weights, dst), engine);
            return Prepared{dnnl::matmul(pd),
                            {{DNNL_ARG_SRC, random_memory(pd.src_desc(), engine, stream, 1)},
                             {DNNL_ARG_WEIGHTS, random_memory(pd.weights_desc(), engine, stream, 2)},
                             {DNNL_ARG_DST, memory(pd.dst_desc(), engine)}},
                            pd.impl_info_str()};
          }};
}

// One query tile of one (batch·head) row as diffusion/attention.cpp runs it: q·kᵀ with bf16 inputs,
// f32 scores and the 1/√d scale as output scale (k is [keys, d] row-major, read transposed), or
// p·v with bf16 probabilities and values and a bf16 result. Plain layouts: these operands change
// with every row, so nothing can be packed ahead.
Case scores_case(const std::string& name, int64_t queries, int64_t keys, int64_t d) {
  std::ostringstream shape;
  shape << queries << "x" << d << " . " << d << "x" << keys << " -> f32";
  return {"attention", name, shape.str(), 2.0 * static_cast<double>(queries * keys * d) / 1e9,
          [=](const dnnl::engine& engine, dnnl::stream& stream) {
            const memory::desc q({queries, d}, Type::bf16, Tag::ab), k_t({d, keys}, Type::bf16, Tag::ba),
                scores({queries, keys}, Type::f32, Tag::ab);
            dnnl::primitive_attr scaled;
            scaled.set_output_scales(0, {1.0f / std::sqrt(static_cast<float>(d))});
            const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(q, k_t, scores), scaled, engine);
            return Prepared{dnnl::matmul(pd),
                            {{DNNL_ARG_SRC, random_memory(q, engine, stream, 3)},
                             {DNNL_ARG_WEIGHTS, random_memory(k_t, engine, stream, 4)},
                             {DNNL_ARG_DST, memory(scores, engine)}},
                            pd.impl_info_str()};
          }};
}

Case mix_case(const std::string& name, int64_t queries, int64_t keys, int64_t d) {
  std::ostringstream shape;
  shape << queries << "x" << keys << " . " << keys << "x" << d << " -> bf16";
  return {"attention", name, shape.str(), 2.0 * static_cast<double>(queries * keys * d) / 1e9,
          [=](const dnnl::engine& engine, dnnl::stream& stream) {
            const memory::desc p({queries, keys}, Type::bf16, Tag::ab), v({keys, d}, Type::bf16, Tag::ab),
                out({queries, d}, Type::bf16, Tag::ab);
            const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(p, v, out), engine);
            return Prepared{dnnl::matmul(pd),
                            {{DNNL_ARG_SRC, random_memory(p, engine, stream, 5)},
                             {DNNL_ARG_WEIGHTS, random_memory(v, engine, stream, 6)},
                             {DNNL_ARG_DST, memory(out, engine)}},
                            pd.impl_info_str()};
          }};
}

// A 3×3 convolution, stride 1, padding 1, bf16 in and out, f32 accumulation, no bias. `nhwc`:
// activations channels-last as the model keeps them (ATen's channels-last tensors); otherwise
// oneDNN picks every layout (its blocked ones), the best it can do when a caller adapts to it.
Case conv_case(const std::string& group, const std::string& name, int64_t batch, int64_t channels, int64_t size,
               bool nhwc) {
  std::ostringstream shape;
  shape << batch << "x" << channels << "x" << size << "^2 3x3 -> " << channels << (nhwc ? " nhwc" : " any");
  const double gflop = 2.0 * static_cast<double>(batch * channels * channels * 9 * size * size) / 1e9;
  // The nominal count includes the taps that fall on the zero padding, which oneDNN's brgconv
  // skips, so on small images its nominal rate can pass the ceiling; the share of real taps says by
  // how much: per axis (3·size − 2) of 3·size taps touch the image.
  const double real_taps = std::pow((3.0 * static_cast<double>(size) - 2) / (3.0 * static_cast<double>(size)), 2);
  char note[64];
  std::snprintf(note, sizeof note, "(%.1f %% of the taps inside the image)", 100 * real_taps);
  Case c{group, name, shape.str(), gflop, [=](const dnnl::engine& engine, dnnl::stream& stream) {
            const Tag activations = nhwc ? Tag::nhwc : Tag::any;
            const memory::desc src({batch, channels, size, size}, Type::bf16, activations),
                weights({channels, channels, 3, 3}, Type::bf16, Tag::any),
                dst({batch, channels, size, size}, Type::bf16, activations);
            const dnnl::convolution_forward::desc desc(dnnl::prop_kind::forward_inference,
                                                       dnnl::algorithm::convolution_direct, src, weights, dst,
                                                       {1, 1}, {1, 1}, {1, 1});
            const dnnl::convolution_forward::primitive_desc pd(desc, engine);
            return Prepared{dnnl::convolution_forward(pd),
                            {{DNNL_ARG_SRC, random_memory(pd.src_desc(), engine, stream, 7)},
                             {DNNL_ARG_WEIGHTS, random_memory(pd.weights_desc(), engine, stream, 8)},
                             {DNNL_ARG_DST, memory(pd.dst_desc(), engine)}},
                            pd.impl_info_str()};
          }};
  c.note = note;
  return c;
}

// The shapes that carry the UNet's and the VAE decoder's work (sd-v2.1-base-4view at 32² latents,
// diffusion/config.h): model channels 320 × (1, 2, 4, 4), 64 channels per head, context 77 × 1024.
std::vector<Case> all_cases() {
  constexpr int64_t kBatch = 32, kFrames = 8, kHead = 64, kContextTokens = 77, kContextDim = 1024;
  std::vector<Case> cases;
  for (const auto& [size, channels] : std::vector<std::pair<int64_t, int64_t>>{{32, 320}, {16, 640}, {8, 1280}}) {
    const int64_t tokens = kBatch * size * size;
    const std::string level = std::to_string(size) + "^2 ";
    cases.push_back(linear_case(level + "proj/q/k/v/out", tokens, channels, channels));
    cases.push_back(linear_case(level + "GEGLU proj", tokens, channels, 8 * channels));
    cases.push_back(linear_case(level + "FF out", tokens, 4 * channels, channels));
  }
  cases.push_back(linear_case("32^2 attn2 k/v (context)", kBatch * kContextTokens, kContextDim, 320));
  // Self-attention sees the 8 frames of a group together: keys = 8·h·w. attention.cpp tiles the
  // queries so that one tile's f32 scores stay at 16 MiB.
  for (const int64_t size : {32, 16, 8}) {
    const int64_t keys = kFrames * size * size;
    const int64_t tile = std::min<int64_t>((int64_t{16} << 20) / (keys * 4), keys);
    const std::string level = std::to_string(size) + "^2 attn1 ";
    cases.push_back(scores_case(level + "q.k^T tile", tile, keys, kHead));
    cases.push_back(mix_case(level + "p.v tile", tile, keys, kHead));
  }
  cases.push_back(scores_case("32^2 attn2 q.k^T", 32 * 32, kContextTokens, kHead));
  cases.push_back(mix_case("32^2 attn2 p.v", 32 * 32, kContextTokens, kHead));
  for (const bool nhwc : {true, false}) {
    cases.push_back(conv_case("conv", "UNet 32^2 resblock", kBatch, 320, 32, nhwc));
    cases.push_back(conv_case("conv", "UNet 16^2 resblock", kBatch, 640, 16, nhwc));
    cases.push_back(conv_case("conv", "UNet 8^2 resblock", kBatch, 1280, 8, nhwc));
    cases.push_back(conv_case("conv", "UNet 4^2 resblock", kBatch, 1280, 4, nhwc));
  }
  // The decoder runs bf16 in passes of 2 images (diffusion/vae.cpp keeps the largest activation
  // near 64 MiB), so that is the batch of its convolutions.
  for (const bool nhwc : {true, false}) {
    cases.push_back(conv_case("vae", "VAE dec 32^2 mid/up3", 2, 512, 32, nhwc));
    cases.push_back(conv_case("vae", "VAE dec 64^2 up2", 2, 512, 64, nhwc));
    cases.push_back(conv_case("vae", "VAE dec 128^2 up1", 2, 256, 128, nhwc));
    cases.push_back(conv_case("vae", "VAE dec 256^2 up0", 2, 128, 256, nhwc));
  }
  return cases;
}

// Best seconds per execution over `repeat` samples of about `sample_seconds` (after a warm-up run
// that also sizes the samples). With OMP_WAIT_POLICY=PASSIVE the threads sleep at oneDNN's barriers,
// so the CPU share of these lines may sit a little below 1 on a quiet machine too.
Timing time_primitive(const Prepared& p, dnnl::stream& stream, int threads, int repeat, double sample_seconds) {
  auto run = [&](int64_t times) {
    const double t0 = a3d::wall_seconds();
    for (int64_t i = 0; i < times; ++i) p.primitive.execute(stream, p.args);
    stream.wait();
    return a3d::wall_seconds() - t0;
  };
  run(1);
  const double once = run(1);
  const int64_t times = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(sample_seconds / once)));
  Timing t = time_samples(repeat, threads, [&] { return run(times); });
  t.best_seconds /= static_cast<double>(times);
  return t;
}

// ---------------------------------------------------------------------------------------------
// Options.

std::vector<std::string> split(const std::string& list) {
  std::vector<std::string> items;
  std::string item;
  std::istringstream in(list);
  while (std::getline(in, item, ',')) items.push_back(item);
  if (!list.empty() && list.back() == ',') items.emplace_back();
  return items;
}

std::vector<int> parse_threads(const std::string& list) {
  std::vector<int> threads;
  for (const std::string& item : split(list)) {
    char* end = nullptr;
    const long n = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || n < 1 || n > 1024)
      a3d::invalid_argument("option --threads: '{}' is not a thread count from 1 to 1024 (list: e.g. 1,2)", item);
    threads.push_back(static_cast<int>(n));
  }
  if (threads.empty()) a3d::invalid_argument("option --threads: no thread count given (e.g. 1,2)");
  return threads;
}

std::set<std::string> parse_only(const std::string& list) {
  const std::set<std::string> known{"peak", "linear", "attention", "conv", "vae"};
  std::set<std::string> only;
  for (const std::string& item : split(list)) {
    if (!known.count(item))
      a3d::invalid_argument("option --only: '{}' is not one of peak, linear, attention, conv, vae", item);
    only.insert(item);
  }
  if (only.empty()) a3d::invalid_argument("option --only: nothing selected");
  return only;
}

struct Options {
  std::vector<int> threads;
  int repeat;
  double sample_seconds;
  std::set<std::string> only;
};

Options parse_options(const std::vector<std::string>& argv) {
  const a3d::tools::Args args(argv);
  args.allow_only({"threads", "repeat", "sample-seconds", "only"});
  if (!args.positional().empty()) a3d::invalid_argument("unexpected argument '{}'", args.positional().front());
  Options o;
  o.threads = parse_threads(args.get("threads", "1,2"));
  o.repeat = args.get_int("repeat", 5);
  if (o.repeat < 1 || o.repeat > 1000) a3d::invalid_argument("option --repeat: {} is not from 1 to 1000", o.repeat);
  o.sample_seconds = args.get_double("sample-seconds", 0.2);
  if (!(o.sample_seconds > 0 && o.sample_seconds <= 60))
    a3d::invalid_argument("option --sample-seconds: {} is not in (0, 60]", o.sample_seconds);
  o.only = parse_only(args.get("only", "peak,linear,attention,conv,vae"));
  return o;
}

void print_load(const char* when) {
  double load[3] = {0, 0, 0};
  if (getloadavg(load, 3) == 3) std::printf("load average %s: %.2f %.2f %.2f\n", when, load[0], load[1], load[2]);
}

void run(const Options& o) {
  __builtin_cpu_init();
  const bool has_bf16 = __builtin_cpu_supports("avx512bf16");
  const bool has_avx512 = __builtin_cpu_supports("avx512f");
  const dnnl_version_t* v = dnnl_version();
  const char* wait_policy = std::getenv("OMP_WAIT_POLICY");
  std::printf("bench_bf16_peak: oneDNN %d.%d.%d (%s), OpenMP max threads %d, OMP_WAIT_POLICY=%s\n", v->major,
              v->minor, v->patch, v->hash, omp_get_max_threads(), wait_policy ? wait_policy : "(unset)");
  std::printf("cpu: avx512f %s, avx512_bf16 %s; best of %d samples of ~%.2f s each\n", has_avx512 ? "yes" : "no",
              has_bf16 ? "yes" : "no", o.repeat, o.sample_seconds);
  print_load("at start");

  std::vector<Loop> loops;
  if (has_bf16) {
    loops.push_back({"vdpbf16ps", 8, 8 * kFlopPerDpbf16, dpbf16_loop<8>});
    loops.push_back({"vdpbf16ps", 16, 16 * kFlopPerDpbf16, dpbf16_loop<16>});
    loops.push_back({"vdpbf16ps", 24, 24 * kFlopPerDpbf16, dpbf16_loop<24>});
  }
  if (has_avx512) {
    loops.push_back({"vfmadd f32", 8, 8 * kFlopPerFma, fma_loop<8>});
    loops.push_back({"vfmadd f32", 16, 16 * kFlopPerFma, fma_loop<16>});
    loops.push_back({"vfmadd f32", 24, 24 * kFlopPerFma, fma_loop<24>});
  }

  const std::vector<Case> cases = all_cases();
  const dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  dnnl::stream stream(engine);
  for (const int threads : o.threads) {
    omp_set_num_threads(threads);
    std::printf("\n== %d thread%s ==\n", threads, threads == 1 ? "" : "s");
    std::printf("%-2s %-10s %-28s %-34s %10s %9s %8s  %-8s  %s\n", "t", "group", "case", "shape", "ms", "GFLOP/s",
                "% ceil", "cpu", "oneDNN implementation");
    if (!has_bf16) std::printf("vdpbf16ps: skipped, this CPU has no AVX512_BF16 (no bf16 ceiling: %% reads n/a)\n");
    if (!has_avx512 && o.only.count("peak")) std::printf("vfmadd f32: skipped, this CPU has no AVX-512F\n");
    // The ceiling is measured whenever a line needs it for its %, the f32 loops only when asked.
    std::optional<double> ceiling;
    for (const Loop& loop : loops) {
      const bool bf16 = loop.name == "vdpbf16ps";
      if (!o.only.count("peak") && !bf16) continue;
      const auto [gflops, cpu_share] = loop_gflops(loop, threads, o.repeat, o.sample_seconds);
      if (bf16) ceiling = std::max(ceiling.value_or(0), gflops);
      const std::string accumulators = std::to_string(loop.accumulators) + " zmm accumulators";
      std::printf("%-2d %-10s %-28s %-34s %10s %9.1f %8s  cpu %.2f\n", threads, "peak", loop.name.c_str(),
                  accumulators.c_str(), "", gflops, "", cpu_share);
    }
    if (ceiling)
      std::printf("%-2d %-10s %-28s %-34s %10s %9.1f %8s\n", threads, "ceiling", "vdpbf16ps, best of the above", "",
                  "", *ceiling, "100.0");
    for (const Case& c : cases) {
      if (!o.only.count(c.group)) continue;
      try {
        const Prepared p = c.prepare(engine, stream);
        const Timing t = time_primitive(p, stream, threads, o.repeat, o.sample_seconds);
        const double gflops = c.gflop / t.best_seconds;
        char share[16] = "n/a";
        if (ceiling) std::snprintf(share, sizeof share, "%.1f", 100.0 * gflops / *ceiling);
        std::printf("%-2d %-10s %-28s %-34s %10.3f %9.1f %8s  cpu %.2f  %s %s\n", threads, c.group.c_str(),
                    c.name.c_str(), c.shape.c_str(), 1e3 * t.best_seconds, gflops, share, t.cpu_share, p.impl.c_str(),
                    c.note.c_str());
      } catch (const dnnl::error& e) {
        std::printf("%-2d %-10s %-28s %-34s  oneDNN cannot run this here: %s\n", threads, c.group.c_str(),
                    c.name.c_str(), c.shape.c_str(), e.what());
      }
      std::fflush(stdout);
    }
  }
  std::printf("\n");
  print_load("at end");
}

}  // namespace

int main(int argc, char** argv) {
  try {
    run(parse_options(std::vector<std::string>(argv + 1, argv + argc)));
  } catch (const a3d::tools::HelpRequested& help) {
    std::printf("%s", a3d::tools::help_text("bench_bf16_peak [options]",
                                            "This CPU's bf16 ceiling (vdpbf16ps loop) and oneDNN's bf16 "
                                            "matmul/convolution at the UNet's and VAE's shapes.",
                                            help)
                          .c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_bf16_peak: %s\n", e.what());
    return 2;
  }
  return 0;
}
