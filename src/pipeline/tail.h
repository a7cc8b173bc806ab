// The Articulate job's options and result, and the tail both modes share once targets exist:
// correspondences → annealed robust solve → refinement by analysis by synthesis (refine.h) →
// posed GLB and contact sheet. The target-image mode (target_mode.h) and the text mode
// (text_mode.h) differ only in where the targets come from.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "asset/gltf_save.h"
#include "asset/model.h"
#include "core/error.h"
#include "core/progress.h"
#include "keypoints/find_correspondences.h"
#include "keypoints/pose_guided.h"
#include "pipeline/refine.h"
#include "render/camera.h"
#include "render/renderer.h"
#include "solve/solve.h"

namespace a3d::pipeline {

// Pose-guided re-matching (keypoints/pose_guided.h) between two solves: the first solve's pose
// predicts where every source pixel lands in each target; matches far from their prediction are
// dropped, new ones are searched for around the predictions, and the pose is solved again from the
// first one with the re-matched set. Only for the classical matcher, whose correlation assumes the
// target shows the asset's own texture. The job's correspondences become the re-matched set.
struct RematchOptions {
  // Off by default: on the keypoint benchmark's 13 render → animation-frame pairs it puts 98
  // instead of 96 of 104 views on the per-view target, but the second pose is not closer to the
  // truth (MPJPE higher on 10 of 13 pairs, by ≤ 0.33 points; benchmarks/keypoints/REPORT.md).
  bool enabled = false;
  // The radius is this many noise scales of the first solve (σ̂ per image coordinate, from the
  // median residual of the pairs its last round kept), and at least `min_radius_px`.
  double radius_noise_scales = 3.0;
  double min_radius_px = 3.0;
  // A predicted point counts as visible when the solved pose's render shows a surface point
  // within this many pixels' worth (at the point's depth) of it at the predicted pixel.
  double visibility_tolerance_px = 2.0;
  keypoints::PoseGuidedOptions matching;
  // Robust scales of the second solve (empty = keep the first solve's pose).
  std::vector<double> resolve_loss_scales_px{3.0};
};

struct ArticulateOptions {
  int views = 8;            // reference view set (render::reference_views)
  int image_size = 256;     // source renders and target views, square
  int max_views = 12;
  render::RenderOptions render;
  keypoints::CorrespondenceRequest keypoints;
  // The job also solves the skeleton roots' translations: a sitting, lying or jumping target moves
  // the hips, which rotations alone can only imitate by bending the legs (benchmarks/pipeline/
  // REPORT.md, "Pose quality").
  solve::SolveOptions solve = [] {
    solve::SolveOptions o;
    o.solve_translation = true;
    // The root's rotation too: a body that turns, rears or lies down turns at its root, which
    // the small per-view root rotations cannot follow (benchmarks/pipeline/REPORT.md: all 270
    // frames, median 1.12 → 0.89 %).
    o.free_joints = {"all"};
    return o;
  }();
  // Robust-loss scales of successive solve rounds (each from the previous pose, dropping pairs
  // still further off than three scales); see solve_annealed in tail.cpp.
  std::vector<double> loss_scales_px{32.0, 8.0, 3.0};
  RematchOptions rematch;
  RefineOptions refine;  // analysis-by-synthesis rounds after the first solve
  asset::SaveOptions save;
};

struct StageTiming {
  std::string stage;
  double seconds = 0;
};

struct ArticulateResult {
  std::vector<uint8_t> glb;                      // the posed, still-rigged asset
  asset::Pose pose;
  std::map<std::string, Eigen::Quaternionf> joint_rotations;  // local rotation by joint name
  solve::SolveResult solve;
  keypoints::CorrespondenceResult correspondences;
  std::vector<render::Camera> cameras;
  render::Framing framing;
  std::vector<render::ViewImages> source_renders;  // rest pose
  std::vector<cv::Mat> targets;                    // RGBA8, as given
  std::vector<render::ViewImages> posed_renders;   // the solved pose, same cameras
  cv::Mat contact_sheet;                           // source | target | posed per view, RGB8
  // The first solve (round 0) and each refinement round, the main chain's then an alternative
  // start's (RefineRound::start); `chosen_round` indexes this list: the round whose pose,
  // correspondences and solve the result holds (−1: the rest pose explained the matches best).
  std::vector<RefineRound> rounds;
  int chosen_round = 0;
  std::vector<StageTiming> timings;
  double total_seconds() const;
};

// A failed job: the stage's error (same code, the message names the stage) with what the job had
// produced before it — source renders, targets, correspondences — kept for inspection.
class JobFailure : public Error {
 public:
  JobFailure(const Error& error, std::shared_ptr<const ArticulateResult> partial)
      : Error(error.code(), error.what()), partial_(std::move(partial)) {}
  const ArticulateResult& partial() const { return *partial_; }

 private:
  std::shared_ptr<const ArticulateResult> partial_;
};

// The cameras and framing every stage of a job shares.
std::vector<render::Camera> job_cameras(const ArticulateOptions& options);
render::Framing job_framing(const asset::Asset& asset);

// The pieces of the solve → predict → re-match → solve wiring, public so that the keypoints
// benchmark measures exactly what the job runs.
//
// The annealed robust solve of per-view correspondences (each round from the previous pose, with
// the next robust scale, dropping pairs further off than three scales); from `initial` (nullptr =
// rest).
solve::SolveResult solve_correspondences(const asset::Asset& asset, const render::Framing& framing,
                                         const std::vector<render::Camera>& cameras,
                                         const std::vector<keypoints::ViewCorrespondences>& views,
                                         const std::vector<double>& loss_scales_px,
                                         const solve::SolveOptions& options, const asset::Pose* initial = nullptr,
                                         const CancellationToken& cancel = {}, const ProgressFn& progress = {});

// The re-matching radius from the solve's residual scale (RematchOptions).
double rematch_radius_px(const solve::SolveResult& solved, const RematchOptions& options);

// Per view, where the solved pose (with its per-view root rotation) puts every source pixel's
// surface point, and whether the solved pose's render shows that point there.
std::vector<keypoints::DensePrediction> predict_source_pixels(render::Renderer& renderer, const asset::Asset& asset,
                                                              const render::Framing& framing,
                                                              const std::vector<render::Camera>& cameras,
                                                              const std::vector<keypoints::SourceView>& sources,
                                                              const solve::SolveResult& solved,
                                                              const render::RenderOptions& render_options,
                                                              double visibility_tolerance_px);

// Every view re-matched against its prediction within `radius_px` (the classical options give the
// target-mask tolerance, the verification and the lifting).
std::vector<keypoints::ViewCorrespondences> rematch_views(const std::vector<keypoints::SourceView>& sources,
                                                          const std::vector<keypoints::TargetView>& targets,
                                                          const keypoints::SourceGeometry& geometry,
                                                          const std::vector<keypoints::ViewCorrespondences>& views,
                                                          const std::vector<keypoints::DensePrediction>& predictions,
                                                          double radius_px, const RematchOptions& options,
                                                          const keypoints::ClassicalOptions& classical,
                                                          std::vector<keypoints::RematchCounts>* counts = nullptr);

}  // namespace a3d::pipeline
