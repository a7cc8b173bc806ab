#include "asset/gltf_io.h"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <new>

#include <spdlog/spdlog.h>
#include <stb_image.h>

#include "asset/asset_builder.h"
#include "asset/gltf_document.h"
#include "asset/gltf_precheck.h"
#include "core/sha256.h"
#include "core/error.h"

namespace a3d::asset {
namespace {

namespace fs = std::filesystem;

// State shared with tinygltf's callbacks for one load.
struct LoadContext {
  std::string name;
  const LoadLimits* limits = nullptr;
  GltfDocument* document = nullptr;
  std::vector<Texture>* images = nullptr;
  std::vector<std::string>* warnings = nullptr;
  fs::path root;            // canonical folder external files must stay in; empty: none allowed
  size_t bytes_budget = 0;  // what external files may still add
  size_t pixels_decoded = 0;  // by the images loaded so far
};

std::string sniff_mime(const unsigned char* bytes, int size) {
  if (size >= 8 && std::memcmp(bytes, "\x89PNG", 4) == 0) return "image/png";
  if (size >= 3 && bytes[0] == 0xFF && bytes[1] == 0xD8 && bytes[2] == 0xFF) return "image/jpeg";
  return "application/octet-stream";
}

// tinygltf image callback: keeps the encoded bytes (for saving) and decodes RGBA8 for the renderer,
// checking the declared size before stb allocates anything.
bool load_image(tinygltf::Image* image, const int index, std::string* err, std::string*, int, int,
                const unsigned char* bytes, int size, void* user) {
  auto& ctx = *static_cast<LoadContext*>(user);
  if (index < 0 || size < 0) {
    if (err) *err += "invalid image\n";
    return false;
  }
  const size_t i = size_t(index);
  if (ctx.images->size() <= i) {
    ctx.images->resize(i + 1);
    ctx.document->image_bytes.resize(i + 1);
    ctx.document->image_mime.resize(i + 1);
  }
  ctx.document->image_bytes[i].assign(bytes, bytes + size);
  ctx.document->image_mime[i] = image->mimeType.empty() ? sniff_mime(bytes, size) : image->mimeType;
  int w = 0, h = 0, comp = 0;
  if (size == 0 || !stbi_info_from_memory(bytes, size, &w, &h, &comp)) {
    const std::string msg = fmt::format("image {} '{}' is not a PNG or JPEG this loader can decode; it is kept but not used",
                                        index, image->name);
    spdlog::warn("{}: {}", ctx.name, msg);
    ctx.warnings->push_back(msg);
    return true;
  }
  if (w <= 0 || h <= 0 || size_t(w) > ctx.limits->max_texture_size || size_t(h) > ctx.limits->max_texture_size)
    fail(ErrorCode::kResourceExhausted, "{}: image {} is {}x{} pixels, the limit is {} per side", ctx.name, index, w, h,
         ctx.limits->max_texture_size);
  // From the header too, before stb allocates: the sum over images bounds the asset's memory.
  const size_t image_pixels = size_t(w) * size_t(h);
  if (ctx.pixels_decoded + image_pixels > ctx.limits->max_texture_pixels)
    fail(ErrorCode::kResourceExhausted,
         "{}: image {} ({}x{}) takes the decoded textures to {} pixels, the limit is {} per asset",
         ctx.name, index, w, h, ctx.pixels_decoded + image_pixels, ctx.limits->max_texture_pixels);
  ctx.pixels_decoded += image_pixels;
  unsigned char* pixels = stbi_load_from_memory(bytes, size, &w, &h, &comp, 4);
  if (!pixels) {
    const std::string msg = fmt::format("image {} '{}' could not be decoded ({}); it is kept but not used", index,
                                        image->name, stbi_failure_reason());
    spdlog::warn("{}: {}", ctx.name, msg);
    ctx.warnings->push_back(msg);
    return true;
  }
  Texture& tex = (*ctx.images)[i];
  tex.width = w;
  tex.height = h;
  tex.rgba.assign(pixels, pixels + size_t(w) * size_t(h) * 4);
  stbi_image_free(pixels);
  image->width = w;
  image->height = h;
  image->component = 4;
  image->bits = 8;
  image->pixel_type = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
  return true;
}

// File-system callbacks that confine tinygltf to the asset's folder (tinygltf also probes the
// current directory, and would follow absolute paths).
bool inside_root(const LoadContext& ctx, const std::string& path, fs::path* resolved) {
  if (ctx.root.empty()) return false;
  std::error_code ec;
  const fs::path p = fs::weakly_canonical(fs::path(path), ec);
  if (ec) return false;
  auto [root_end, p_end] = std::mismatch(ctx.root.begin(), ctx.root.end(), p.begin(), p.end());
  if (root_end != ctx.root.end()) return false;
  if (resolved) *resolved = p;
  return true;
}

bool fs_exists(const std::string& path, void* user) {
  fs::path p;
  std::error_code ec;
  return inside_root(*static_cast<LoadContext*>(user), path, &p) && fs::is_regular_file(p, ec);
}

std::string fs_expand(const std::string& path, void*) { return path; }  // no ~ or $VAR expansion

bool fs_read(std::vector<unsigned char>* out, std::string* err, const std::string& path, void* user) {
  auto& ctx = *static_cast<LoadContext*>(user);
  fs::path p;
  if (!inside_root(ctx, path, &p)) {
    if (err) *err += "outside the asset's folder";
    return false;
  }
  std::error_code ec;
  const auto size = fs::file_size(p, ec);
  if (ec || size > ctx.bytes_budget)
    fail(ErrorCode::kResourceExhausted, "{}: external file '{}' would exceed the {}-byte limit", ctx.name,
         p.filename().string(), ctx.limits->max_bytes);
  std::ifstream in(p, std::ios::binary);
  out->resize(size);
  if (!in.read(reinterpret_cast<char*>(out->data()), std::streamsize(size))) {
    if (err) *err += "cannot read";
    return false;
  }
  ctx.bytes_budget -= size;
  return true;
}

bool fs_write(std::string* err, const std::string&, const std::vector<unsigned char>&, void*) {
  if (err) *err += "writing is not allowed while loading";
  return false;
}

std::string first_lines(const std::string& text, size_t max_chars = 400) {
  std::string s = text.substr(0, max_chars);
  for (char& c : s)
    if (c == '\n') c = ' ';
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

Asset load(std::span<const uint8_t> bytes, const std::string& name, const LoadLimits& limits, UriPolicy policy,
           const fs::path& folder, size_t external_budget) {
  const auto t0 = std::chrono::steady_clock::now();
  if (bytes.size() > limits.max_bytes)
    fail(ErrorCode::kResourceExhausted, "{}: {} bytes, the limit is {}", name, bytes.size(), limits.max_bytes);
  const Container container = check_container(bytes, name);
  check_json(container, name, policy, limits);

  auto document = std::make_shared<GltfDocument>();
  std::vector<Texture> images;
  std::vector<std::string> warnings;
  LoadContext ctx{name, &limits, document.get(), &images, &warnings, {}, external_budget};
  if (policy == UriPolicy::kInsideFolder) {
    std::error_code ec;
    ctx.root = fs::weakly_canonical(folder, ec);
  }
  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(load_image, &ctx);
  loader.SetFsCallbacks({fs_exists, fs_expand, fs_read, fs_write, &ctx});
  std::string err, warn;
  bool ok = false;
  try {
    const std::string base = policy == UriPolicy::kInsideFolder ? ctx.root.string() : std::string();
    if (container.binary)
      ok = loader.LoadBinaryFromMemory(&document->model, &err, &warn, bytes.data(), unsigned(bytes.size()), base);
    else
      ok = loader.LoadASCIIFromString(&document->model, &err, &warn, container.json.data(),
                                      unsigned(container.json.size()), base);
  } catch (const Error&) {
    throw;
  } catch (const std::bad_alloc&) {
    fail(ErrorCode::kResourceExhausted, "{}: out of memory while parsing", name);
  } catch (const std::exception& e) {
    invalid_argument("{}: corrupt glTF: {}", name, first_lines(e.what()));
  }
  if (!ok) invalid_argument("{}: corrupt glTF: {}", name, first_lines(err.empty() ? warn : err));
  if (!warn.empty()) warnings.push_back("glTF parser: " + first_lines(warn));
  images.resize(document->model.images.size());
  document->image_bytes.resize(document->model.images.size());
  document->image_mime.resize(document->model.images.size());

  Asset asset;
  try {
    asset = build_asset(document, std::move(images), name, limits, std::move(warnings));
  } catch (const Error&) {
    throw;
  } catch (const std::bad_alloc&) {
    fail(ErrorCode::kResourceExhausted, "{}: out of memory while building the asset", name);
  } catch (const std::exception& e) {
    invalid_argument("{}: invalid glTF: {}", name, first_lines(e.what()));
  }
  asset.content_hash = sha256_hex(bytes);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  spdlog::info("asset {}: {} vertices, {} triangles, {} joints, {} clips, {} warnings ({:.1f} ms)", name,
               asset.mesh.vertex_count(), asset.mesh.triangle_count(), asset.skeleton.joints.size(),
               asset.clips.size(), asset.warnings.size(), ms);
  return asset;
}

}  // namespace

Asset load_asset_bytes(std::span<const uint8_t> bytes, const std::string& name, const LoadLimits& limits) {
  return load(bytes, name, limits, UriPolicy::kEmbeddedOnly, {}, 0);
}

Asset load_asset_file(const std::string& path, const LoadLimits& limits) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) not_found("asset file '{}' does not exist or is not a file", path);
  const auto size = fs::file_size(path, ec);
  if (ec) not_found("cannot read asset file '{}': {}", path, ec.message());
  if (size > limits.max_bytes)
    fail(ErrorCode::kResourceExhausted, "{}: {} bytes, the limit is {}", path, size, limits.max_bytes);
  std::ifstream in(path, std::ios::binary);
  std::vector<uint8_t> bytes(size);
  if (!in.read(reinterpret_cast<char*>(bytes.data()), std::streamsize(size)))
    not_found("cannot read asset file '{}'", path);
  const fs::path p(path);
  return load(bytes, p.filename().string(), limits, UriPolicy::kInsideFolder, fs::absolute(p).parent_path(),
              limits.max_bytes - size);
}

}  // namespace a3d::asset
