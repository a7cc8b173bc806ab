#include "diffusion/torch_threads.h"

#include <malloc.h>

#include <ATen/Parallel.h>
#include <spdlog/spdlog.h>

#include "diffusion/tensor_allocator.h"

namespace a3d::diffusion {

void tune_allocator_for_tensors() {
  // The largest mmap threshold glibc accepts on 64-bit (HEAP_MAX / 2 = 32 MiB); larger blocks are
  // still mmap()ed. Trimming off: freed memory stays in the process for the next temporary.
  const bool ok = mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1 && mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1 &&
                  mallopt(M_TOP_PAD, 64 << 20) == 1;
  if (!ok) spdlog::warn("mallopt refused the tensor allocator settings; large temporaries stay on mmap");
  // Blocks above the mmap threshold are reused by the caching allocator instead.
  install_caching_tensor_allocator();
}

int apply_torch_threads(const ThreadSettings& settings) {
  tune_allocator_for_tensors();
  const int wanted = resolve(settings).intra_op;
  if (at::get_num_threads() != wanted) {
    at::set_num_threads(wanted);
    spdlog::debug("libtorch intra-op threads: {}", wanted);
  }
  return at::get_num_threads();
}

}  // namespace a3d::diffusion
