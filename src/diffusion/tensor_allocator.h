// A caching CPU allocator for libtorch tensors. glibc serves every block above 32 MiB (its largest
// mmap threshold) with a fresh mmap() and unmaps it on free, so each of the UNet's large per-op
// temporaries, allocated and freed hundreds of times per forward, paid its page faults and page
// zeroing again: ~30 % of the process's CPU time was system time (benchmarks/diffusion/REPORT.md).
// Blocks from 16 MiB up are kept on free, keyed by size (rounded to 2 MiB), and handed to the
// next request of that size; smaller blocks go straight to malloc, whose heap already reuses them.
//
// The allocator is process-wide by nature (libtorch has one CPU allocator): install it once at
// start; installing again is a no-op.
#pragma once

#include <cstdint>

namespace a3d::diffusion {

struct TensorCacheStats {
  int64_t cached_bytes = 0;  // free blocks held for reuse
  int64_t hits = 0, misses = 0;  // large requests served from the cache / from the system
};

// Registers the caching allocator as libtorch's CPU allocator, holding at most
// `max_cached_bytes` of free blocks (a block that would exceed it is returned to the system).
void install_caching_tensor_allocator(int64_t max_cached_bytes = int64_t{1} << 30);
TensorCacheStats tensor_cache_stats();

}  // namespace a3d::diffusion
