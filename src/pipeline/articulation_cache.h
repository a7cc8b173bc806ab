// The text mode's cache of prepared source sides: what every prompt on one asset shares (renders,
// VAE latents, the DDIM inversion, the renders' keypoint data), kept so that N prompts cost one
// inversion. The entries are opaque here; text_mode.cpp defines and sizes them.
#pragma once

#include <cstddef>
#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>

namespace a3d::pipeline {

// The source side of one asset under one set of options (renders, VAE latents, inversion
// trajectory, source keypoint views); defined in text_mode.cpp.
struct PreparedSource;

struct ArticulationCacheLimits {
  size_t max_entries = 4;
  size_t max_bytes = size_t{2} << 30;  // tensors and images held, as counted by the entries
};

struct ArticulationCacheStats {
  int64_t hits = 0, misses = 0, evictions = 0;
  size_t entries = 0, bytes = 0;
};

// Bounded LRU of prepared sources, shared by jobs (thread-safe). Two jobs that miss the same key at
// once both prepare it; the second insert replaces the first (same content), so the cost is time,
// never a wrong result.
class ArticulationCache {
 public:
  explicit ArticulationCache(ArticulationCacheLimits limits = {});

  // Counts a hit or a miss.
  std::shared_ptr<const PreparedSource> find(const std::string& key);
  // `bytes` is what the entry holds (the text mode counts its tensors and images). Evicts least
  // recently used entries until both limits hold; an entry larger than max_bytes on its own is
  // not kept.
  void insert(const std::string& key, std::shared_ptr<const PreparedSource> entry, size_t bytes);
  void clear();
  ArticulationCacheStats stats() const;

 private:
  struct Entry {
    std::string key;
    std::shared_ptr<const PreparedSource> value;
    size_t bytes = 0;
  };
  void evict_locked();
  ArticulationCacheLimits limits_;
  mutable std::mutex mutex_;
  std::list<Entry> lru_;  // most recent first
  std::map<std::string, std::list<Entry>::iterator> index_;
  ArticulationCacheStats stats_;
};

}  // namespace a3d::pipeline
