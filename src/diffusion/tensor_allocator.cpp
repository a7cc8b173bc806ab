#include "diffusion/tensor_allocator.h"

#include <cstdlib>
#include <map>
#include <mutex>
#include <new>
#include <unordered_map>

#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>

namespace a3d::diffusion {
namespace {

constexpr size_t kCachedFrom = size_t{16} << 20;  // below this malloc's heap reuses blocks itself
constexpr size_t kGranule = size_t{2} << 20;      // sizes round up to this (and align to it: THP)
constexpr size_t kAlignment = 64;                 // what libtorch's own CPU allocator guarantees

class CachingTensorAllocator final : public c10::Allocator {
 public:
  c10::DataPtr allocate(size_t n) const override {
    void* p = acquire(n);
    return {p, p, &release, c10::Device(c10::DeviceType::CPU)};
  }
  // The context is the data pointer, so libtorch's raw interface (used by oneDNN's scratch
  // memory) works too.
  c10::DeleterFnPtr raw_deleter() const override { return &release; }

  static CachingTensorAllocator& instance() {
    static CachingTensorAllocator* allocator = new CachingTensorAllocator;  // outlives every tensor
    return *allocator;
  }

  void set_limit(int64_t bytes) {
    std::lock_guard lock(mutex_);
    limit_ = bytes;
  }
  TensorCacheStats stats() const {
    std::lock_guard lock(mutex_);
    return stats_;
  }

 private:
  void* acquire(size_t n) const {
    if (n == 0) return nullptr;
    if (n < kCachedFrom) return system_alloc(n, kAlignment);
    const size_t size = (n + kGranule - 1) / kGranule * kGranule;
    {
      std::lock_guard lock(mutex_);
      if (auto it = free_.find(size); it != free_.end()) {
        void* p = it->second;
        free_.erase(it);
        stats_.cached_bytes -= static_cast<int64_t>(size);
        ++stats_.hits;
        live_.emplace(p, size);
        return p;
      }
      ++stats_.misses;
    }
    void* p = system_alloc(size, kGranule);
    std::lock_guard lock(mutex_);
    live_.emplace(p, size);
    return p;
  }

  static void release(void* p) {
    if (p == nullptr) return;
    CachingTensorAllocator& self = instance();
    {
      std::lock_guard lock(self.mutex_);
      auto it = self.live_.find(p);
      if (it != self.live_.end()) {
        const size_t size = it->second;
        self.live_.erase(it);
        if (self.stats_.cached_bytes + static_cast<int64_t>(size) <= self.limit_) {
          self.free_.emplace(size, p);
          self.stats_.cached_bytes += static_cast<int64_t>(size);
          return;
        }
      }
    }
    std::free(p);
  }

  static void* system_alloc(size_t n, size_t alignment) {
    void* p = nullptr;
    if (posix_memalign(&p, alignment, n) != 0) throw std::bad_alloc();
    return p;
  }

  mutable std::mutex mutex_;
  mutable std::unordered_map<void*, size_t> live_;  // large blocks handed out
  mutable std::multimap<size_t, void*> free_;       // large blocks kept for reuse
  mutable TensorCacheStats stats_;
  int64_t limit_ = 0;
};

}  // namespace

void install_caching_tensor_allocator(int64_t max_cached_bytes) {
  CachingTensorAllocator& allocator = CachingTensorAllocator::instance();
  allocator.set_limit(max_cached_bytes);
  // Priority 1 outranks libtorch's default CPU allocator (0).
  if (c10::GetCPUAllocator() != &allocator) c10::SetCPUAllocator(&allocator, 1);
}

TensorCacheStats tensor_cache_stats() { return CachingTensorAllocator::instance().stats(); }

}  // namespace a3d::diffusion
