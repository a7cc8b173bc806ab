// The storage quota (max_data_bytes): what data_dir may hold (results, uploaded assets, jobs.db),
// so that no client can fill the volume. Checked when work is admitted (a new job, an upload):
// over the quota, expired jobs and assets no job refers to are removed first, and only if that
// is not enough is the work refused with RESOURCE_EXHAUSTED naming the quota.
#pragma once

#include <cstdint>
#include <functional>
#include <mutex>

#include "server/asset_store.h"
#include "server/config.h"
#include "server/job_store.h"

namespace a3d::server {

class DataQuota {
 public:
  // `expire` removes expired finished jobs (JobManager::expire_now).
  DataQuota(const ServerConfig& config, const JobStore& store, AssetStore& assets,
            std::function<void()> expire);

  bool enabled() const { return config_.max_data_bytes > 0; }
  int64_t used_bytes() const;
  // Throws kResourceExhausted when data_dir stays over max_data_bytes after eviction.
  void admit(const char* what);

 private:
  const ServerConfig& config_;
  const JobStore& store_;
  AssetStore& assets_;
  std::function<void()> expire_;
  std::mutex mu_;  // one eviction at a time
};

}  // namespace a3d::server
