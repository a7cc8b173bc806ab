#include "server/asset_store.h"

#include <atomic>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include <spdlog/spdlog.h>

#include "core/error.h"
#include "server/shared_assets.h"

namespace a3d::server {
namespace fs = std::filesystem;

AssetStore::AssetStore(std::string dir) : dir_(std::move(dir)) {
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) fail(ErrorCode::kFailedPrecondition, "asset store '{}': {}", dir_, ec.message());
  // Uploads that a crash cut short leave their temp files; no upload runs before the store opens.
  int removed = 0;
  for (const auto& entry : fs::directory_iterator(dir_, ec)) {
    if (entry.path().filename().string().rfind(".upload-", 0) != 0) continue;
    std::error_code remove_ec;
    if (fs::remove(entry.path(), remove_ec)) ++removed;
  }
  if (removed > 0) spdlog::info("asset store '{}': removed {} interrupted uploads", dir_, removed);
  for (const auto& entry : fs::directory_iterator(dir_, ec))
    if (entry.is_regular_file(ec)) bytes_ += static_cast<int64_t>(entry.file_size(ec));
}

int64_t AssetStore::remove_unreferenced(const std::vector<std::string>& referenced, double min_age_s) {
  const std::set<std::string> keep(referenced.begin(), referenced.end());
  const auto now = fs::file_time_type::clock::now();
  int64_t freed = 0;
  int removed = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir_, ec)) {
    const std::string name = entry.path().filename().string();
    if (!is_sha256_hex(name) || keep.count(name)) continue;
    std::error_code stat_ec;
    const auto age = std::chrono::duration<double>(now - entry.last_write_time(stat_ec)).count();
    const uintmax_t size = entry.file_size(stat_ec);
    if (stat_ec || age < min_age_s) continue;
    std::error_code remove_ec;
    if (fs::remove(entry.path(), remove_ec)) {
      freed += static_cast<int64_t>(size);
      ++removed;
    }
  }
  bytes_ -= freed;
  if (removed > 0)
    spdlog::info("asset store '{}': removed {} assets no job refers to ({} bytes)", dir_, removed, freed);
  // The shared copies go by the same rule: `referenced` names every replica's jobs.
  if (shared_) freed += shared_->remove_unreferenced_assets(referenced, min_age_s);
  return freed;
}

std::string AssetStore::path_of(const std::string& sha256) const {
  if (!is_sha256_hex(sha256))
    invalid_argument("asset sha256 '{}' is not 64 lower-case hex digits", sha256);
  return dir_ + "/" + sha256;
}

bool AssetStore::contains(const std::string& sha256) const {
  return fs::exists(path_of(sha256)) || (shared_ && shared_->has_asset(sha256));
}

std::string AssetStore::put(const std::string& bytes, bool* already_present) {
  // Content-addressed: an asset already stored is not written again (the common case of many
  // jobs on one asset sent inline).
  const std::string digest = sha256_hex(bytes);
  if (fs::exists(path_of(digest)) && (!shared_ || shared_->has_asset(digest))) {
    if (already_present) *already_present = true;
    return digest;
  }
  Upload upload(*this, static_cast<int64_t>(bytes.size()));
  upload.append(bytes);
  return upload.commit(already_present);
}

std::string AssetStore::get(const std::string& sha256) const {
  const std::string path = path_of(sha256);
  std::ifstream in(path, std::ios::binary);
  if (in) return std::string(std::istreambuf_iterator<char>(in), {});
  if (shared_) {
    if (std::optional<std::string> bytes = shared_->get_asset(sha256)) {
      keep_local(sha256, *bytes);
      return std::move(*bytes);
    }
  }
  not_found("asset sha256 {} is not on this server (upload it with UploadAsset)", sha256);
}

void AssetStore::keep_local(const std::string& sha256, const std::string& bytes) const {
  Upload copy(*this, static_cast<int64_t>(bytes.size()));
  copy.append(bytes);
  bool present = false;
  if (copy.commit_local(&present) != sha256)
    internal_error("asset store: the shared copy of asset {} has another digest", sha256);
}

AssetStore::Upload::Upload(const AssetStore& store, int64_t max_bytes)
    : store_(store), max_bytes_(max_bytes) {
  static std::atomic<uint64_t> counter{0};
  temp_path_ = fmt::format("{}/.upload-{}-{}", store_.dir_, std::random_device{}(), ++counter);
  file_ = std::fopen(temp_path_.c_str(), "wb");
  if (!file_) internal_error("asset store: cannot create '{}'", temp_path_);
}

AssetStore::Upload::~Upload() {
  if (file_) std::fclose(file_);
  std::error_code ec;
  fs::remove(temp_path_, ec);
}

void AssetStore::Upload::append(const std::string& data) {
  if (size_ + static_cast<int64_t>(data.size()) > max_bytes_)
    invalid_argument("asset is larger than the limit of {} bytes (max_asset_bytes)", max_bytes_);
  if (std::fwrite(data.data(), 1, data.size(), file_) != data.size())
    internal_error("asset store: write to '{}' failed", temp_path_);
  hash_.update(data.data(), data.size());
  size_ += static_cast<int64_t>(data.size());
}

std::string AssetStore::Upload::commit(bool* already_present) {
  bool local = false;
  const std::string digest = commit_local(&local);
  bool shared = false;
  if (store_.shared_) {
    // Every replica must find it, also when this one had a local copy already.
    shared = store_.shared_->has_asset(digest);
    if (!shared) {
      std::ifstream in(store_.path_of(digest), std::ios::binary);
      if (!in) internal_error("asset store: cannot read back asset {}", digest);
      store_.shared_->put_asset(digest, std::string(std::istreambuf_iterator<char>(in), {}));
    }
  }
  if (already_present) *already_present = store_.shared_ ? shared : local;
  return digest;
}

std::string AssetStore::Upload::commit_local(bool* already_present) {
  if (std::fclose(file_) != 0) internal_error("asset store: closing '{}' failed", temp_path_);
  file_ = nullptr;
  const std::string digest = hash_.hex_digest();
  const std::string path = store_.path_of(digest);
  const bool present = fs::exists(path);
  if (!present) {
    std::error_code ec;
    fs::rename(temp_path_, path, ec);  // atomic: a reader never sees a half-written asset
    if (ec) internal_error("asset store: rename to '{}' failed: {}", path, ec.message());
    store_.bytes_ += size_;
  }
  if (already_present) *already_present = present;
  return digest;
}

}  // namespace a3d::server
