#include "diffusion/safetensors.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <set>

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace a3d::diffusion {

namespace {

// Headers of real checkpoints are a few hundred KiB; anything far larger is a corrupt length.
constexpr uint64_t kMaxHeaderBytes = 256ull << 20;

const std::vector<std::pair<std::string, at::ScalarType>>& dtype_table() {
  static const std::vector<std::pair<std::string, at::ScalarType>> table = {
      {"F64", at::kDouble}, {"F32", at::kFloat},  {"F16", at::kHalf}, {"BF16", at::kBFloat16},
      {"I64", at::kLong},   {"I32", at::kInt},    {"I16", at::kShort}, {"I8", at::kChar},
      {"U8", at::kByte},    {"BOOL", at::kBool},
  };
  return table;
}

}  // namespace

at::ScalarType safetensors_dtype(const std::string& name) {
  for (const auto& [n, t] : dtype_table())
    if (n == name) return t;
  invalid_argument("safetensors dtype '{}' is not supported", name);
}

std::string safetensors_dtype_name(at::ScalarType dtype) {
  for (const auto& [n, t] : dtype_table())
    if (t == dtype) return n;
  invalid_argument("tensor dtype {} cannot be stored in safetensors", c10::toString(dtype));
}

struct SafetensorsFile::Mapping {
  void* address = nullptr;
  size_t size = 0;
  ~Mapping() {
    if (address != nullptr && address != MAP_FAILED) munmap(address, size);
  }
};

SafetensorsFile SafetensorsFile::open(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) not_found("{}: cannot open: {}", path, std::strerror(errno));
  struct stat st {};
  if (fstat(fd, &st) != 0) {
    ::close(fd);
    not_found("{}: cannot stat: {}", path, std::strerror(errno));
  }
  const auto file_size = static_cast<uint64_t>(st.st_size);
  if (file_size < 8) {
    ::close(fd);
    invalid_argument("{}: not a safetensors file ({} bytes, shorter than the 8-byte header length)",
                     path, file_size);
  }
  auto mapping = std::make_shared<Mapping>();
  mapping->size = file_size;
  // Private + writable: pages stay shared with the page cache until someone writes to a tensor
  // view, and such a write can never reach the file.
  mapping->address = mmap(nullptr, file_size, PROT_READ | PROT_WRITE, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (mapping->address == MAP_FAILED) internal_error("{}: mmap failed: {}", path, std::strerror(errno));
  const auto* bytes = static_cast<const uint8_t*>(mapping->address);

  uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | bytes[i];
  if (header_len > kMaxHeaderBytes || header_len > file_size - 8)
    invalid_argument("{}: header length {} does not fit the file size {}", path, header_len, file_size);

  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes + 8, bytes + 8 + header_len);
  } catch (const nlohmann::json::exception& e) {
    invalid_argument("{}: header is not valid JSON: {}", path, e.what());
  }
  if (!header.is_object()) invalid_argument("{}: header is not a JSON object", path);

  SafetensorsFile file;
  file.path_ = path;
  file.mapping_ = mapping;
  file.data_ = bytes + 8 + header_len;
  const uint64_t data_size = file_size - 8 - header_len;
  for (const auto& [name, entry] : header.items()) {
    if (name == "__metadata__") {
      if (!entry.is_object()) invalid_argument("{}: __metadata__ is not an object", path);
      for (const auto& [k, v] : entry.items()) {
        if (!v.is_string()) invalid_argument("{}: __metadata__ value '{}' is not a string", path, k);
        file.metadata_[k] = v.get<std::string>();
      }
      continue;
    }
    SafetensorInfo info;
    info.name = name;
    try {
      info.dtype = safetensors_dtype(entry.at("dtype").get<std::string>());
      info.shape = entry.at("shape").get<std::vector<int64_t>>();
      const auto offsets = entry.at("data_offsets").get<std::vector<uint64_t>>();
      if (offsets.size() != 2) invalid_argument("data_offsets must have 2 entries");
      info.begin = offsets[0];
      info.end = offsets[1];
    } catch (const nlohmann::json::exception& e) {
      invalid_argument("{}: tensor '{}': malformed header entry: {}", path, name, e.what());
    } catch (const Error& e) {
      rethrow_with_context(e, fmt::format("{}: tensor '{}'", path, name));
    }
    uint64_t numel = 1;
    for (int64_t d : info.shape) {
      if (d < 0) invalid_argument("{}: tensor '{}': negative dimension {}", path, name, d);
      numel *= static_cast<uint64_t>(d);
    }
    const uint64_t expected = numel * at::elementSize(info.dtype);
    if (info.end < info.begin || info.end > data_size || info.end - info.begin != expected)
      invalid_argument("{}: tensor '{}': data_offsets [{}, {}] do not hold {} bytes inside the {}-byte "
                       "data section", path, name, info.begin, info.end, expected, data_size);
    file.index_.emplace(name, std::move(info));
  }
  return file;
}

std::vector<std::string> SafetensorsFile::names() const {
  std::vector<const SafetensorInfo*> infos;
  for (const auto& [_, info] : index_) infos.push_back(&info);
  std::sort(infos.begin(), infos.end(),
            [](const SafetensorInfo* a, const SafetensorInfo* b) { return a->begin < b->begin; });
  std::vector<std::string> out;
  for (const auto* info : infos) out.push_back(info->name);
  return out;
}

const SafetensorInfo& SafetensorsFile::info(const std::string& name) const {
  const auto it = index_.find(name);
  if (it == index_.end()) not_found("{}: no tensor '{}'", path_, name);
  return it->second;
}

at::Tensor SafetensorsFile::tensor(const std::string& name) const {
  const SafetensorInfo& meta = info(name);
  auto* ptr = const_cast<uint8_t*>(data_ + meta.begin);
  const auto options = at::TensorOptions().dtype(meta.dtype).device(at::kCPU);
  if (reinterpret_cast<uintptr_t>(ptr) % at::elementSize(meta.dtype) != 0) {
    // Misaligned data (legal in the format, rare in practice): kernels expect natural alignment.
    at::Tensor copy = at::empty(meta.shape, options);
    std::memcpy(copy.data_ptr(), ptr, meta.end - meta.begin);
    return copy;
  }
  std::shared_ptr<Mapping> keep = mapping_;
  return at::from_blob(ptr, meta.shape, [keep](void*) mutable { keep.reset(); }, options);
}

void SafetensorsFile::release(const std::string& name) const {
  const SafetensorInfo& meta = info(name);
  const auto page = static_cast<uintptr_t>(sysconf(_SC_PAGESIZE));
  const auto begin = reinterpret_cast<uintptr_t>(data_ + meta.begin);
  const auto end = reinterpret_cast<uintptr_t>(data_ + meta.end);
  // Whole pages only: the pages at either end may hold a neighbour's bytes.
  const uintptr_t first = (begin + page - 1) / page * page, last = end / page * page;
  if (last > first) madvise(reinterpret_cast<void*>(first), last - first, MADV_DONTNEED);
}

at::Tensor SafetensorsFile::tensor(const std::string& name, at::ScalarType dtype) const {
  at::Tensor t = tensor(name);
  return t.scalar_type() == dtype ? t : t.to(dtype);
}

std::map<std::string, at::Tensor> SafetensorsFile::tensors() const {
  std::map<std::string, at::Tensor> out;
  for (const auto& [name, _] : index_) out.emplace(name, tensor(name));
  return out;
}

void write_safetensors(const std::string& path, const NamedTensors& tensors,
                       const std::map<std::string, std::string>& metadata) {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata.empty()) {
    nlohmann::ordered_json md = nlohmann::ordered_json::object();
    for (const auto& [k, v] : metadata) md[k] = v;
    header["__metadata__"] = md;
  }
  std::vector<at::Tensor> contiguous;
  std::set<std::string> seen;
  uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    if (name == "__metadata__" || !seen.insert(name).second)
      invalid_argument("{}: tensor name '{}' is reserved or repeated", path, name);
    if (!t.defined()) invalid_argument("{}: tensor '{}' is undefined", path, name);
    if (!t.device().is_cpu()) invalid_argument("{}: tensor '{}' is not on the CPU", path, name);
    at::Tensor c = t.contiguous();
    const uint64_t bytes = static_cast<uint64_t>(c.numel()) * c.element_size();
    header[name] = {{"dtype", safetensors_dtype_name(c.scalar_type())},
                    {"shape", c.sizes().vec()},
                    {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
    contiguous.push_back(std::move(c));
  }
  std::string text = header.dump();
  // Pad with spaces so the data section starts 8-byte aligned (f64/i64 views need it).
  while ((text.size() + 8) % 8 != 0) text.push_back(' ');

  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) not_found("{}: cannot open for writing", path);
  uint8_t len_bytes[8];
  uint64_t len = text.size();
  for (int i = 0; i < 8; ++i) len_bytes[i] = static_cast<uint8_t>(len >> (8 * i));
  out.write(reinterpret_cast<const char*>(len_bytes), 8);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
  for (const at::Tensor& c : contiguous)
    out.write(static_cast<const char*>(c.data_ptr()), static_cast<std::streamsize>(c.numel() * c.element_size()));
  out.close();
  if (!out) internal_error("{}: write failed", path);
}

}  // namespace a3d::diffusion
