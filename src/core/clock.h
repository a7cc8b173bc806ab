// Wall and process-CPU clocks in seconds, for benchmarks and stage timings. CPU time of all the
// process's threads is the steadier measure on a shared machine, where wall time depends on load.
#pragma once

#include <chrono>
#include <ctime>

namespace a3d {

inline double wall_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

inline double process_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace a3d
