// The process's peak memory, for the benchmarks' memory columns (beside core/clock.h's clocks).
#pragma once

#include <sys/resource.h>

namespace a3d {

// Peak resident set size of this process so far, in GiB (Linux reports ru_maxrss in KiB).
inline double peak_rss_gb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / (1024.0 * 1024.0);
}

}  // namespace a3d
