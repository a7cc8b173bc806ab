#include "server/data_quota.h"

#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::server {

DataQuota::DataQuota(const ServerConfig& config, const JobStore& store, AssetStore& assets,
                     std::function<void()> expire)
    : config_(config), store_(store), assets_(assets), expire_(std::move(expire)) {}

int64_t DataQuota::used_bytes() const { return store_.data_bytes() + assets_.bytes(); }

void DataQuota::admit(const char* what) {
  if (!enabled() || used_bytes() <= config_.max_data_bytes) return;
  std::lock_guard lock(mu_);
  const int64_t before = used_bytes();
  if (before <= config_.max_data_bytes) return;  // another admission made room meanwhile
  try {
    expire_();
  } catch (const Error& e) {
    spdlog::warn("storage quota: expiring old jobs failed: {}", e.what());
  }
  assets_.remove_unreferenced(store_.referenced_assets(), config_.asset_grace_s);
  const int64_t after = used_bytes();
  spdlog::info("storage quota: {} bytes used of {}; eviction freed {}", after,
               config_.max_data_bytes, before - after);
  if (after > config_.max_data_bytes)
    fail(ErrorCode::kResourceExhausted,
         "the data directory '{}' is over its quota: {} bytes used of max_data_bytes {} after "
         "removing expired jobs and unreferenced assets; the {} is refused until results expire",
         config_.data_dir, after, config_.max_data_bytes, what);
}

}  // namespace a3d::server
