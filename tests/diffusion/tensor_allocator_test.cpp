// The caching tensor allocator: large blocks come back for the next request of their size, small
// ones are untouched, the cache stays within its bound, and libtorch's raw interface (oneDNN's
// scratch memory) round-trips.
#include <gtest/gtest.h>

#include <ATen/ATen.h>
#include <c10/core/CPUAllocator.h>

#include "diffusion/tensor_allocator.h"

namespace a3d::diffusion {
namespace {

constexpr int64_t kMiB = int64_t{1} << 20;

TEST(TensorAllocator, ReusesLargeBlocksAndKeepsItsBound) {
  install_caching_tensor_allocator(256 * kMiB);
  void* first = nullptr;
  {
    at::Tensor t = at::empty({64 * kMiB / 4}, at::kFloat);  // 64 MiB
    t.fill_(1.0f);
    first = t.data_ptr();
  }
  const TensorCacheStats after_free = tensor_cache_stats();
  EXPECT_GE(after_free.cached_bytes, 64 * kMiB);
  {
    at::Tensor again = at::empty({64 * kMiB / 4}, at::kFloat);
    EXPECT_EQ(again.data_ptr(), first);  // the freed block, no new pages
    EXPECT_EQ(tensor_cache_stats().hits, after_free.hits + 1);
    again.fill_(2.0f);
    EXPECT_EQ(again.sum().item<double>(), 2.0 * 64 * kMiB / 4);
  }
  // Small tensors bypass the cache.
  const int64_t misses = tensor_cache_stats().misses;
  { at::Tensor small = at::ones({1024}); EXPECT_EQ(small.sum().item<double>(), 1024.0); }
  EXPECT_EQ(tensor_cache_stats().misses, misses);

  // Many distinct large sizes freed at once: the cache holds at most its bound.
  {
    std::vector<at::Tensor> held;
    for (int i = 0; i < 12; ++i) held.push_back(at::empty({(20 + 6 * i) * kMiB}, at::kByte));
  }
  EXPECT_LE(tensor_cache_stats().cached_bytes, 256 * kMiB);
}

TEST(TensorAllocator, RawInterfaceRoundTrips) {
  install_caching_tensor_allocator(256 * kMiB);
  c10::Allocator* allocator = c10::GetCPUAllocator();
  ASSERT_NE(allocator->raw_deleter(), nullptr);
  for (size_t n : {size_t{100}, size_t{40} << 20}) {
    void* p = allocator->raw_allocate(n);
    ASSERT_NE(p, nullptr);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(p) % 64, 0u);
    static_cast<char*>(p)[n - 1] = 7;
    allocator->raw_deallocate(p);
  }
  EXPECT_EQ(allocator->allocate(0).get(), nullptr);
}

}  // namespace
}  // namespace a3d::diffusion
