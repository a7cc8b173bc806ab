// The reference's optimiser, kept for comparison (docs/solve.md, "The reference optimiser"): Adam
// on the mean squared pixel reprojection error through the same skinning, one raw quaternion (w, x,
// y, z) per free joint normalised in the forward pass, identity start, constant learning rate,
// libtorch autograd. No robust loss, no prior, no per-view rotation, like the reference.
#pragma once

#include <string>
#include <vector>

#include "asset/model.h"
#include "solve/solve.h"

namespace a3d::solve {

struct AdamOptions {
  std::vector<std::string> free_joints;  // as SolveOptions::free_joints
  bool solve_translation = false;        // per-root translations as in SolveOptions (the reference has none)
  double learning_rate = 1e-3;
  int max_iterations = 1000;
  double max_time_s = 60.0;
  // Stop as soon as the RMS pixel error is at or below this (0 = run all iterations): the
  // benchmark's "time to reach the same error".
  double stop_at_rms_px = 0.0;
  int threads = 1;  // libtorch intra-op threads (process-wide setting, restored afterwards)
};

struct AdamResult {
  asset::Pose pose;
  int iterations = 0;
  double time_s = 0;
  double initial_rms_px = 0, final_rms_px = 0, best_rms_px = 0;
  bool reached_target = false;      // stop_at_rms_px was reached
  double time_to_target_s = -1;     // when it was reached
  // The same two in process CPU seconds (steadier than wall time on a loaded machine).
  double cpu_time_s = 0, cpu_time_to_target_s = -1;
};

AdamResult adam_baseline(const SolveInput& input, const AdamOptions& options);

}  // namespace a3d::solve
