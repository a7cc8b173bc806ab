// Safetensors files: read by memory-mapping (tensors are views of the mapping, converted only when
// a different dtype is asked for) and written with an optional __metadata__ string map.
// Format: u64-LE header length n, n bytes of JSON {name: {dtype, shape, data_offsets}}, raw data.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <ATen/ATen.h>

namespace a3d::diffusion {

struct SafetensorInfo {
  std::string name;
  at::ScalarType dtype = at::kFloat;
  std::vector<int64_t> shape;
  uint64_t begin = 0;  // byte offsets relative to the data section
  uint64_t end = 0;
};

class SafetensorsFile {
 public:
  // Maps the file and validates the header (offsets, sizes, dtypes). Errors name the file.
  static SafetensorsFile open(const std::string& path);

  const std::string& path() const { return path_; }
  std::vector<std::string> names() const;  // in data-offset order
  bool contains(const std::string& name) const { return index_.count(name) != 0; }
  const SafetensorInfo& info(const std::string& name) const;  // kNotFound naming file and key
  const std::map<std::string, std::string>& metadata() const { return metadata_; }

  // A tensor that views the mapping (no copy; the mapping lives as long as any such tensor).
  // The mapping is private copy-on-write, so writing into it never changes the file.
  at::Tensor tensor(const std::string& name) const;
  // As `tensor`, converted to `dtype` only when the stored dtype differs.
  at::Tensor tensor(const std::string& name, at::ScalarType dtype) const;
  // Tells the kernel that the mapping's pages of `name` will not be read again soon (a converted
  // copy replaced the view), so they leave the resident set; a later read faults them back in
  // from the file, unchanged.
  void release(const std::string& name) const;
  // Every tensor by name (views).
  std::map<std::string, at::Tensor> tensors() const;

 private:
  struct Mapping;
  std::string path_;
  std::shared_ptr<Mapping> mapping_;
  const uint8_t* data_ = nullptr;  // first byte after the header
  std::map<std::string, SafetensorInfo> index_;
  std::map<std::string, std::string> metadata_;
};

using NamedTensors = std::vector<std::pair<std::string, at::Tensor>>;

// Writes CPU tensors (any supported dtype, made contiguous) in the given order. Names must be
// unique and not "__metadata__".
void write_safetensors(const std::string& path, const NamedTensors& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// "F32", "BF16", ... ↔ at::ScalarType; unsupported names/types are kInvalidArgument.
at::ScalarType safetensors_dtype(const std::string& name);
std::string safetensors_dtype_name(at::ScalarType dtype);

}  // namespace a3d::diffusion
