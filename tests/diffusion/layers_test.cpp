// The f32 Linear's oneDNN route (a 1×1 convolution over a channels-last view) computes the same
// product as at::linear, for every input layout and rank it meets, with and without bias; and how
// layer weights come out of a file (channels-last convolutions, converted tensors' pages released).
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <fstream>
#include <string>

#include <ATen/ATen.h>

#include "diffusion/layers.h"
#include "diffusion/safetensors.h"
#include "diffusion/weights.h"
#include "support/test_support.h"

namespace a3d::diffusion {
namespace {

double rel_l2(const at::Tensor& a, const at::Tensor& b) {
  return (a - b).norm().item<double>() / b.norm().item<double>();
}

Linear random_linear(int64_t in, int64_t out, bool bias) {
  Linear l;
  l.weight = at::randn({out, in}).mul_(0.05);
  if (bias) l.bias = at::randn({out});
  return l;
}

TEST(Linear, F32OneDnnRouteEqualsBlasLinear) {
  at::manual_seed(7);
  for (bool bias : {true, false}) {
    const Linear l = random_linear(320, 1280, bias);
    // Rank 3 (tokens), rank 2, a non-contiguous view, and a row count below the oneDNN threshold.
    const at::Tensor tokens = at::randn({2, 1024, 320});
    const at::Tensor rows = at::randn({700, 320});
    const at::Tensor strided = at::randn({320, 2, 600}).permute({1, 2, 0});
    const at::Tensor few = at::randn({3, 320});
    for (const at::Tensor& x : {tokens, rows, strided, few}) {
      const at::Tensor y = l(x);
      const at::Tensor expected = at::linear(x, l.weight, l.bias);
      ASSERT_EQ(y.sizes(), expected.sizes());
      EXPECT_LT(rel_l2(y, expected), 1e-6) << "input " << x.sizes() << (bias ? " with" : " without") << " bias";
    }
  }
}

TEST(Linear, Bf16KeepsItsDtypeAndMatchesF32) {
  at::manual_seed(8);
  const Linear f32 = random_linear(64, 96, true);
  Linear bf16{f32.weight.to(at::kBFloat16), f32.bias.to(at::kBFloat16)};
  const at::Tensor x = at::randn({512, 64});
  const at::Tensor y = bf16(x.to(at::kBFloat16));
  EXPECT_EQ(y.scalar_type(), at::kBFloat16);
  EXPECT_LT(rel_l2(y.to(at::kFloat), f32(x)), 2e-2);
}

// Convolution weights are kept channels-last (oneDNN's layout, so ATen does not re-lay them out on
// every call) with the same values, from random weights and from a file, and what init-weights
// writes from them is the checkpoint's row-major layout.
TEST(Conv2d, WeightsAreChannelsLastWithTheCheckpointsValues) {
  const std::string key = "model.conv.weight";
  Weights random = Weights::random(5);
  const at::Tensor cl = random.take_channels_last(key, {8, 6, 3, 3});
  random.take("model.conv.bias", {8});
  EXPECT_TRUE(cl.is_contiguous(at::MemoryFormat::ChannelsLast));
  EXPECT_TRUE(at::equal(cl, Weights::random(5).take(key, {8, 6, 3, 3})));

  const std::string path = a3d::test::temp_dir("conv-cl") + "/w.safetensors";
  write_safetensors(path, random.taken());
  const at::Tensor stored = SafetensorsFile::open(path).tensor(key);
  EXPECT_TRUE(stored.is_contiguous());
  EXPECT_TRUE(at::equal(stored, cl));

  Weights file = Weights::from_file(path);
  const at::Tensor loaded = file.take_channels_last(key, {8, 6, 3, 3});
  EXPECT_TRUE(loaded.is_contiguous(at::MemoryFormat::ChannelsLast));
  EXPECT_TRUE(at::equal(loaded, cl));
  // The file's pages of that tensor were released; reading the view again faults them back in.
  EXPECT_TRUE(at::equal(SafetensorsFile::open(path).tensor(key), cl));

  const Conv2d conv = Conv2d::take(file, "model.conv.", 6, 8, 3, 1, 1);
  EXPECT_TRUE(conv.weight.is_contiguous(at::MemoryFormat::ChannelsLast));
}

// Resident kB of this process's mappings of `path` (/proc/self/smaps: a header line per mapping,
// "start-end perms offset dev inode path", then its "Field: value" lines).
long resident_kb_of(const std::string& path) {
  std::ifstream smaps("/proc/self/smaps");
  long total = 0;
  bool in_file = false;
  for (std::string line; std::getline(smaps, line);) {
    const std::string first = line.substr(0, line.find(' '));
    const bool header = first.find('-') != std::string::npos &&
                        std::all_of(first.begin(), first.end(), [](char c) { return c == '-' || std::isxdigit(c); });
    if (header)
      in_file = line.size() >= path.size() && line.compare(line.size() - path.size(), path.size(), path) == 0;
    else if (in_file && first == "Rss:")
      total += std::stol(line.substr(4));
  }
  return total;
}

// Weights converted at load (an f32 file taken as bf16) are copies: the file's pages are dropped
// as each is taken, so a bf16 model never holds its f32 file resident beside the copies. Taken in
// the file's own dtype, the tensor is the file's pages themselves.
TEST(Weights, ConvertedTensorsLeaveNoFilePagesResident) {
  const std::string path = a3d::test::temp_dir("weights-release") + "/w.safetensors";
  const at::Tensor big = at::randn({1024, 1024});  // 4 MiB of f32
  write_safetensors(path, {{"w", big}});
  constexpr long kTensorKb = 4096;

  Weights converted = Weights::from_file(path, at::kBFloat16);
  const at::Tensor copy = converted.take("w", {1024, 1024});
  EXPECT_EQ(copy.scalar_type(), at::kBFloat16);
  EXPECT_TRUE(at::equal(copy, big.to(at::kBFloat16)));
  EXPECT_LT(resident_kb_of(path), 64) << "at most the header's and the partial end pages stay";

  Weights same = Weights::from_file(path);
  const at::Tensor aliased = same.take("w", {1024, 1024});
  EXPECT_TRUE(at::equal(aliased, big));  // reads every page of its mapping
  EXPECT_GE(resident_kb_of(path), kTensorKb);
}

}  // namespace
}  // namespace a3d::diffusion
