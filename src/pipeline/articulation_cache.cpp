#include "pipeline/articulation_cache.h"

namespace a3d::pipeline {

ArticulationCache::ArticulationCache(ArticulationCacheLimits limits) : limits_(limits) {}

std::shared_ptr<const PreparedSource> ArticulationCache::find(const std::string& key) {
  std::lock_guard lock(mutex_);
  auto it = index_.find(key);
  if (it == index_.end()) {
    ++stats_.misses;
    return nullptr;
  }
  ++stats_.hits;
  lru_.splice(lru_.begin(), lru_, it->second);
  return it->second->value;
}

void ArticulationCache::insert(const std::string& key, std::shared_ptr<const PreparedSource> entry, size_t bytes) {
  if (!entry) return;
  std::lock_guard lock(mutex_);
  if (auto it = index_.find(key); it != index_.end()) {
    stats_.bytes -= it->second->bytes;
    lru_.erase(it->second);
    index_.erase(it);
  }
  if (bytes > limits_.max_bytes || limits_.max_entries == 0) return;
  stats_.bytes += bytes;
  lru_.push_front({key, std::move(entry), bytes});
  index_[key] = lru_.begin();
  evict_locked();
  stats_.entries = lru_.size();
}

void ArticulationCache::evict_locked() {
  while (!lru_.empty() && (lru_.size() > limits_.max_entries || stats_.bytes > limits_.max_bytes)) {
    stats_.bytes -= lru_.back().bytes;
    index_.erase(lru_.back().key);
    lru_.pop_back();
    ++stats_.evictions;
  }
  stats_.entries = lru_.size();
}

void ArticulationCache::clear() {
  std::lock_guard lock(mutex_);
  lru_.clear();
  index_.clear();
  stats_.entries = 0;
  stats_.bytes = 0;
}

ArticulationCacheStats ArticulationCache::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

}  // namespace a3d::pipeline
