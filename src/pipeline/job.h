// Internal to the pipeline room: the pieces both modes of the Articulate job share — the weighted
// progress plan, stage timing with stage-named errors, and the common tail (keypoints → annealed
// solve → save) that poses the asset once targets exist.
#pragma once

#include <chrono>
#include <functional>
#include <string>
#include <type_traits>
#include <vector>

#include "core/error.h"
#include "pipeline/tail.h"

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

// Fewer pairs than this left by an annealing round's threshold end the annealing (the previous
// round's pose stands): three points are the least that hold even a rigid pose in one view.
inline constexpr size_t kMinAnnealedPairs = 6;

// The solve's input from per-view correspondences seen through `cameras` (indexed by view).
solve::SolveInput solve_input(const asset::Asset& asset, const render::Framing& framing,
                              const std::vector<render::Camera>& cameras,
                              const std::vector<keypoints::ViewCorrespondences>& views);

// The annealed robust solve (tail.cpp): one solve per scale, each from the previous pose,
// dropping the pairs further off than three scales. `progress` gets the fraction of all rounds.
// When a round would keep fewer than kMinAnnealedPairs pairs the annealing ends with the previous
// round's pose and `annealing_note` (if given) says so; otherwise it is left empty.
solve::SolveResult solve_annealed(solve::SolveInput input, const std::vector<double>& scales,
                                  const solve::SolveOptions& options, const CancellationToken& cancel,
                                  const std::function<void(double, const ProgressEvent&)>& progress,
                                  std::string* annealing_note = nullptr);

// The plan indices of the tail's three stages.
struct TailStages {
  size_t keypoints, solve, refine, save;
};

// Adds "keypoints", "solve", "refine" and "save" to `plan` with the given total weight.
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

// The refinement rounds (refine.h) after the first solve in `result`: replaces result.solve and
// result.correspondences with those of the round whose pose's render overlaps the target
// silhouettes best, and fills result.rounds and result.chosen_round. `progress` gets the
// refinement's own fraction and a message.
void refine_by_synthesis(render::Renderer& renderer, const asset::Asset& asset,
                         const std::vector<keypoints::TargetView>& targets, const ArticulateOptions& options,
                         const keypoints::KeypointModels& models, const CancellationToken& cancel,
                         const std::function<void(double, const std::string&)>& progress,
                         ArticulateResult& result);

// A pose the refinement may also start a chain of rounds from (RefineOptions::rolled_starts).
struct AlternativeStart {
  std::string name;  // for the rounds' records and the log
  asset::Pose pose;
};

// The rest pose rolled by +90° and −90° about the longer horizontal axis of its bounding box
// (about its centre), then lowered or raised to stand on the rest pose's floor: a body lying on
// its side.
std::vector<AlternativeStart> rolled_starts(const asset::Asset& asset);

// Each target's foreground mask (given, or derived from its background; keypoints/masks.h).
std::vector<cv::Mat> target_masks(const std::vector<keypoints::TargetView>& targets);

// Mean over views of |render ∩ target| / |render ∪ target| of the foreground masks.
double silhouette_iou(const std::vector<render::ViewImages>& renders, const std::vector<cv::Mat>& masks);

// Each target's luminance, slightly blurred: image_distance's fixed side, computed once per job.
std::vector<cv::Mat> blurred_luminance(const std::vector<keypoints::TargetView>& targets);

// Mean over views of the mean absolute luminance difference (0..1) between the render and the
// target, both slightly blurred, over the union of their foreground masks: how unlike the targets
// the pose looks, where the silhouette overlap sees only the outline.
double image_distance(const std::vector<render::ViewImages>& renders, const std::vector<cv::Mat>& blurred_targets,
                      const std::vector<cv::Mat>& masks);

// Job-level checks shared by both modes (views, image size, triangles).
void validate_job(const asset::Asset& asset, const ArticulateOptions& options);

}  // namespace a3d::pipeline::detail
