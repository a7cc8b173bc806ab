// Content-addressed store of uploaded assets: data_dir/assets/<sha256>. An asset uploaded once is
// referenced by any number of jobs by its digest. With a store shared by replicas
// (set_shared), every asset is also written there, and one that only another replica received
// is read from there and kept in data_dir/assets as a local copy.
#pragma once

#include <atomic>
#include <cstdint>
#include <vector>
#include <memory>
#include <cstdio>
#include <string>

#include "core/sha256.h"

namespace a3d::server {

class SharedAssets;

class AssetStore {
 public:
  explicit AssetStore(std::string dir);
  // Before the first use.
  void set_shared(SharedAssets* shared) { shared_ = shared; }

  // Writes the asset unless present; returns its digest. `already_present` tells which.
  std::string put(const std::string& bytes, bool* already_present = nullptr);
  bool contains(const std::string& sha256) const;
  // Throws kNotFound naming the digest when it was never uploaded.
  std::string get(const std::string& sha256) const;

  int64_t bytes() const { return bytes_.load(); }  // of the stored assets
  // Deletes the assets not in `referenced` that are older than `min_age_s` (an upload whose job
  // is not submitted yet must survive); returns the bytes freed.
  int64_t remove_unreferenced(const std::vector<std::string>& referenced, double min_age_s);

  // A streaming upload: bytes go to a temporary file while hashed, and the file is moved to its
  // digest name on commit(). Throws kInvalidArgument past `max_bytes`.
  class Upload {
   public:
    Upload(const AssetStore& store, int64_t max_bytes);
    ~Upload();
    void append(const std::string& data);
    int64_t size() const { return size_; }
    // Returns the digest; `already_present` tells whether the store (the shared one, when
    // set) had it already.
    std::string commit(bool* already_present);
    // Only the local copy: data_dir/assets.
    std::string commit_local(bool* already_present);

   private:
    const AssetStore& store_;
    int64_t max_bytes_;
    int64_t size_ = 0;
    std::string temp_path_;
    std::FILE* file_ = nullptr;
    Sha256 hash_;
  };

 private:
  std::string path_of(const std::string& sha256) const;
  // Writes `bytes` (of digest `sha256`) as the local copy: temp file + rename.
  void keep_local(const std::string& sha256, const std::string& bytes) const;
  std::string dir_;
  SharedAssets* shared_ = nullptr;
  mutable std::atomic<int64_t> bytes_{0};
};

}  // namespace a3d::server
