// Uploaded assets in a store shared by replicas: content-addressed blobs (SHA-256), so that an
// asset uploaded to (or sent inline to) one replica can be used by a job that another replica
// runs. The PostgreSQL store implements it; the AssetStore keeps a local copy of what it read.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace a3d::server {

class SharedAssets {
 public:
  virtual ~SharedAssets() = default;
  // Stores the blob under its digest unless present (the same bytes are never written twice).
  virtual void put_asset(const std::string& sha256, const std::string& bytes) = 0;
  virtual bool has_asset(const std::string& sha256) const = 0;
  virtual std::optional<std::string> get_asset(const std::string& sha256) const = 0;
  // Deletes the blobs not in `referenced` stored more than `min_age_s` ago; returns bytes freed.
  virtual int64_t remove_unreferenced_assets(const std::vector<std::string>& referenced, double min_age_s) = 0;
};

}  // namespace a3d::server
