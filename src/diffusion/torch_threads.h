// Applies a3d::ThreadSettings to libtorch: the one place diffusion work gets its intra-op thread
// count (OpenMP/BLAS/oneDNN inside ATen), so concurrent jobs do not oversubscribe the cores.
#pragma once

#include "core/threads.h"

namespace a3d::diffusion {

// at::set_num_threads(resolve(settings).intra_op); returns the count now in effect. Also applies
// tune_allocator_for_tensors(), so every process that runs diffusion work gets it.
int apply_torch_threads(const ThreadSettings& settings);

// glibc malloc serves blocks above its mmap threshold with fresh mmap()s and returns freed heap
// tops to the kernel, so the UNet's large per-op temporaries (tens of MB, allocated and freed
// hundreds of times per forward) each pay page faults and page zeroing: measured as ~40 % system
// time. This keeps big blocks on the heap and stops trimming (the memory is reused by the next
// op of the same size), and installs the caching tensor allocator (tensor_allocator.h) for the
// blocks above glibc's largest mmap threshold. Process-wide and idempotent; call once at start.
void tune_allocator_for_tensors();

}  // namespace a3d::diffusion
