// Internal to the pipeline room: the pieces both modes of the Articulate job share — the weighted
// progress plan, stage timing with stage-named errors, and the common tail (keypoints → annealed
// solve → save) that poses the asset once targets exist.
#pragma once

#include <chrono>
#include <string>
#include <type_traits>
#include <vector>

#include "core/error.h"
#include "pipeline/articulate.h"

namespace a3d::pipeline::detail {

// The job's stages with their expected shares of the work; report() maps a stage's own fraction to
// the whole job's, so one stream covers every stage and its ETA is honest when the weights are.
class JobPlan {
 public:
  explicit JobPlan(const ProgressFn& fn);
  size_t add(std::string stage, double weight);  // returns the stage's index in the plan
  // Stages must be reported in plan order for the job fraction to rise monotonically.
  void report(size_t index, double stage_fraction, std::string message, ProgressEvent event = {}) const;
  double fraction(size_t index, double stage_fraction) const;

 private:
  struct Entry {
    std::string stage;
    double weight;
  };
  const ProgressFn& fn_;
  std::vector<Entry> entries_;
  mutable std::vector<double> starts_;  // prefix sums, rebuilt when entries change
  mutable double total_ = 0;
  std::chrono::steady_clock::time_point start_;
  void rebuild() const;
};

class Timer {
 public:
  Timer() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

// Runs one stage, recording its time and prefixing any error with the stage's name.
template <typename Fn>
auto run_stage(const char* stage, std::vector<StageTiming>& timings, Fn&& fn) {
  Timer timer;
  try {
    if constexpr (std::is_void_v<decltype(fn())>) {
      fn();
      timings.push_back({stage, timer.seconds()});
    } else {
      auto out = fn();
      timings.push_back({stage, timer.seconds()});
      return out;
    }
  } catch (const Error& e) {
    rethrow_with_context(e, stage);
  } catch (const std::exception& e) {
    internal_error("{}: {}", stage, e.what());
  }
}

// The plan indices of the tail's three stages.
struct TailStages {
  size_t keypoints, solve, save;
};

// Adds "keypoints", "solve" and "save" to `plan` with the given total weight.
TailStages add_tail(JobPlan& plan, double weight);

// `result` holds cameras, framing and source_renders already; fills correspondences, targets,
// solve, pose, joint rotations, glb, posed renders and the contact sheet.
void pose_to_targets(render::Renderer& renderer, const asset::Asset& asset,
                     const std::vector<keypoints::SourceView>& sources,
                     const keypoints::SourceGeometry& geometry,
                     const std::vector<keypoints::TargetView>& targets,
                     const ArticulateOptions& options, const keypoints::KeypointModels& models,
                     const CancellationToken& cancel, const JobPlan& plan, const TailStages& stages,
                     ArticulateResult& result);

// Job-level checks shared by both modes (views, image size, triangles).
void validate_job(const asset::Asset& asset, const ArticulateOptions& options);

}  // namespace a3d::pipeline::detail
