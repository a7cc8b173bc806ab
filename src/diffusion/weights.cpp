#include "diffusion/weights.h"

#include <cmath>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::diffusion {

namespace {

std::string shape_string(at::IntArrayRef shape) {
  std::ostringstream s;
  s << shape;
  return s.str();
}

uint64_t fnv1a(const std::string& s, uint64_t seed) {
  uint64_t h = 1469598103934665603ull ^ (seed * 0x9E3779B97F4A7C15ull);
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// A key's role from its name: gains of GroupNorm/LayerNorm are 1-D "…norm….weight" or "ln_….weight".
bool is_norm_gain(const std::string& key, at::IntArrayRef shape) {
  if (shape.size() != 1 || !ends_with(key, ".weight")) return false;
  return key.find("norm") != std::string::npos || key.find("ln_") != std::string::npos;
}

}  // namespace

Weights Weights::from_file(const std::string& path, at::ScalarType dtype) {
  Weights w;
  w.origin_ = path;
  w.dtype_ = dtype;
  w.file_ = std::make_shared<SafetensorsFile>(SafetensorsFile::open(path));
  return w;
}

Weights Weights::random(uint64_t seed, at::ScalarType dtype) {
  Weights w;
  w.origin_ = fmt::format("random weights (seed {})", seed);
  w.dtype_ = dtype;
  w.seed_ = seed;
  return w;
}

bool Weights::contains(const std::string& key) const {
  return file_ ? file_->contains(key) : taken_keys_.count(key) != 0;
}

at::Tensor Weights::take(const std::string& key, at::IntArrayRef shape) {
  at::Tensor t;
  if (file_) {
    if (!file_->contains(key)) not_found("{}: missing key '{}' (expected shape {})", origin_, key, shape_string(shape));
    const SafetensorInfo& info = file_->info(key);
    if (!at::IntArrayRef(info.shape).equals(shape))
      invalid_argument("{}: key '{}' has shape {}, expected {}", origin_, key, shape_string(info.shape),
                       shape_string(shape));
    if (!at::isFloatingType(info.dtype))
      invalid_argument("{}: key '{}' has dtype {}, expected a floating type", origin_, key,
                       safetensors_dtype_name(info.dtype));
    t = file_->tensor(key, dtype_);
    // A converted copy no longer reads the file: dropping its pages now keeps a bf16 load from
    // holding the whole f32 file resident beside the copies until the file closes.
    if (info.dtype != dtype_) file_->release(key);
  } else {
    auto gen = at::make_generator<at::CPUGeneratorImpl>(fnv1a(key, seed_));
    t = at::empty(shape, at::TensorOptions().dtype(at::kFloat));
    if (is_norm_gain(key, shape)) {
      t.normal_(1.0, 0.1, gen);
    } else if (shape.size() >= 2 && key.find("embedding") == std::string::npos) {
      int64_t fan_in = 1;
      for (size_t i = 1; i < shape.size(); ++i) fan_in *= shape[i];
      t.normal_(0.0, 1.0 / std::sqrt(static_cast<double>(fan_in)), gen);
    } else {
      t.normal_(0.0, 0.02, gen);
    }
    t = t.to(dtype_);
  }
  if (taken_keys_.insert(key).second) taken_.emplace_back(key, t);
  return t;
}

at::Tensor Weights::take_channels_last(const std::string& key, at::IntArrayRef shape) {
  const at::Tensor t = take(key, shape);
  if (t.is_contiguous(at::MemoryFormat::ChannelsLast)) return t;
  at::Tensor copy = t.contiguous(at::MemoryFormat::ChannelsLast);
  // Keep the copy only, so loading never holds both layouts (the safetensors writer re-lays
  // tensors out row-major itself).
  if (!taken_.empty() && taken_.back().first == key) taken_.back().second = copy;
  if (file_ && file_->info(key).dtype == t.scalar_type()) file_->release(key);
  return copy;
}

void Weights::check_unexpected(const std::vector<std::string>& prefixes,
                               const std::function<bool(const std::string&)>& tolerated) const {
  if (!file_) return;
  std::vector<std::string> unexpected;
  int tolerated_count = 0;
  for (const std::string& key : file_->names()) {
    if (taken_keys_.count(key)) continue;
    bool in_scope = false;
    for (const std::string& p : prefixes) in_scope = in_scope || key.rfind(p, 0) == 0;
    if (!in_scope) continue;
    if (tolerated && tolerated(key)) ++tolerated_count;
    else unexpected.push_back(key);
  }
  if (!unexpected.empty()) {
    std::string list;
    for (size_t i = 0; i < unexpected.size() && i < 10; ++i) list += (i ? ", '" : "'") + unexpected[i] + "'";
    if (unexpected.size() > 10) list += fmt::format(" and {} more", unexpected.size() - 10);
    invalid_argument("{}: {} unexpected key(s) that no module uses: {}", origin_, unexpected.size(), list);
  }
  if (tolerated_count > 0)
    spdlog::info("{}: {} known-unused keys left unloaded (inference does not need them)", origin_,
                 tolerated_count);
}

}  // namespace a3d::diffusion
