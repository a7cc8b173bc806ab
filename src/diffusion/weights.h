// The weights of a model directory by checkpoint key name. Modules take their tensors by key and
// expected shape while they are built, so a missing or mis-shaped key fails with the key, both
// shapes and the file; after building, `check_unexpected` reports keys nothing took.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "diffusion/safetensors.h"

namespace a3d::diffusion {

class Weights {
 public:
  // Tensors are views of the memory-mapped file when the stored dtype is `dtype`, converted
  // copies otherwise (f16/bf16 checkpoints → f32 compute).
  static Weights from_file(const std::string& path, at::ScalarType dtype = at::kFloat);
  // Seeded random tensors generated on request (init-weights, benchmarks). Each tensor depends
  // only on the seed and its key, not on the order of requests. Scales keep activations O(1):
  // weights N(0, 1/fan_in), norm gains 1 + N(0, 0.1²), biases and embeddings N(0, 0.02²).
  static Weights random(uint64_t seed, at::ScalarType dtype = at::kFloat);

  // The tensor under `key`, which must have `shape` (an empty shape with `scalar` means 0-dim).
  at::Tensor take(const std::string& key, at::IntArrayRef shape);

  // As `take`, in channels-last layout (what oneDNN's convolutions read; ATen would otherwise
  // re-lay the weight out on every call). A file view's pages are released once copied.
  at::Tensor take_channels_last(const std::string& key, at::IntArrayRef shape);

  bool contains(const std::string& key) const;
  const std::string& origin() const { return origin_; }
  at::ScalarType dtype() const { return dtype_; }

  // Keys of the file under any of `prefixes` that were never taken: errors (kInvalidArgument
  // naming up to 10 keys and the file) unless `tolerated(key)` is true, in which case a single
  // summary line is logged.
  void check_unexpected(const std::vector<std::string>& prefixes,
                        const std::function<bool(const std::string&)>& tolerated) const;

  // Everything taken so far in request order (what init-weights writes).
  const NamedTensors& taken() const { return taken_; }

 private:
  std::string origin_;
  at::ScalarType dtype_ = at::kFloat;
  std::shared_ptr<SafetensorsFile> file_;  // null in random mode
  uint64_t seed_ = 0;
  std::set<std::string> taken_keys_;
  NamedTensors taken_;
};

}  // namespace a3d::diffusion
