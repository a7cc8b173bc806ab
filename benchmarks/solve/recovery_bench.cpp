// Ground-truth recovery of the pose solve (issue 4): for the embedded sample and every shared asset
// with clips, frames of several clips are target poses; synthetic correspondences (perfect, 2 px
// noise, 20 % outliers) are solved from the rest pose and scored against the truth. Also: the
// Adam baseline's time to the same reprojection error, and the linear-solver choice, in the same
// run. Writes a Markdown report.
//   bench_solve_recovery [--out REPORT.md] [--frames 5] [--clips 3] [--adam-clips 1]
//                        [--assets all|sample|<relative path>,...]   (A3D_SHARED_DIR overrides ../shared)
//                        [--targets representable|clip] [--cases per-case.csv]
//                        [--prior W] [--translation-prior W] [--adapt 1|0]   (default: SolveOptions')
//                        [--linear-solver sparse|dense|qr] [--start rest|truth]   (truth: a diagnostic)
//                        [--solver-runs 7]   (runs per linear solver on Horse; 0 skips that table)
//                        [--first-stage-exit S] [--second-stage-min-change F]   (SolveOptions' stage stops;
//                        [--min-mse-change PX2]   (0 and 1 turn them off)
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <time.h>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/clock.h"
#include "render/camera.h"
#include "solve/adam_baseline.h"
#include "solve/recovery.h"
#include "solve/solve.h"

namespace {

using namespace a3d;

std::string shared(const std::string& rel) {
  const char* env = std::getenv("A3D_SHARED_DIR");
  return std::string(env && *env ? env : A3D_SHARED_DIR_DEFAULT) + "/" + rel;
}

const std::vector<std::string> kSharedAssets = {
    "assets/khronos/Fox.glb",        "assets/khronos/CesiumMan.glb",  "assets/khronos/RiggedFigure.glb",
    "assets/khronos/SimpleSkin.gltf", "assets/quaternius/Horse.glb",   "assets/quaternius/Deer.glb",
    "assets/quaternius/ShibaInu.glb", "assets/quaternius/Fox.glb",     "assets/quaternius/Alpaca.glb",
    "assets/quaternius/Sheep.glb",    "assets/quaternius/Frog.glb",    "assets/quaternius/Chicken.glb",
    "assets/sketchfab/phoenix_bird.glb"};

struct Condition {
  const char* name;
  float noise_px, outliers;
  double target_mpjpe_pct;
};
const Condition kConditions[] = {{"perfect", 0, 0, 0.5}, {"noise 2 px", 2, 0, 1.0}, {"20 % outliers", 2, 0.2f, 2.0}};

struct Case {
  std::string asset, clip;
  float time = 0;
  int condition = 0;
  int joints = 0, correspondences = 0;
  solve::PoseError error;
  solve::SolveResult result;
  double cpu_ms = 0;
};

// Clips in order of preference: locomotion first, then other large motions.
std::vector<const asset::AnimationClip*> pick_clips(const asset::Asset& a, int count) {
  static const char* preferred[] = {"walk", "gallop", "run", "sit", "jump", "eating", "attack", "death", "idle"};
  std::vector<const asset::AnimationClip*> out;
  auto lower = [](std::string s) {
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
  };
  for (const char* p : preferred)
    for (const auto& c : a.clips)
      if (static_cast<int>(out.size()) < count && lower(c.name).find(p) != std::string::npos &&
          std::find(out.begin(), out.end(), &c) == out.end())
        out.push_back(&c);
  for (const auto& c : a.clips)
    if (static_cast<int>(out.size()) < count && std::find(out.begin(), out.end(), &c) == out.end()) out.push_back(&c);
  return out;
}

struct Tuning {
  double prior_weight = solve::SolveOptions{}.prior_weight;
  double translation_prior_weight = solve::SolveOptions{}.translation_prior_weight;
  bool adapt = solve::SolveOptions{}.adapt_prior_to_noise;
  solve::LinearSolver linear_solver = solve::SolveOptions{}.linear_solver;
  // Diagnostic: "truth" starts every solve from the target pose, which separates local minima
  // (fixed by that start) from the estimator's own error (not fixed by it).
  bool start_at_truth = false;
  double first_stage_prior_scale = solve::SolveOptions{}.first_stage_prior_scale;
  double attachment_prior_weight = solve::SolveOptions{}.attachment_prior_weight;
  double first_stage_exit_scale = solve::SolveOptions{}.first_stage_exit_scale;
  double second_stage_min_scale_change = solve::SolveOptions{}.second_stage_min_scale_change;
  double min_mean_squared_change_px2 = solve::SolveOptions{}.min_mean_squared_change_px2;
  bool correct_noise = solve::SolveOptions{}.correct_noise_for_fitted_unknowns;
  bool verbose = false;  // every solve logs its iterations (spdlog info)
};

solve::SolveOptions recovery_options(const Tuning& tuning) {
  solve::SolveOptions o;
  o.prior_weight = tuning.prior_weight;
  o.translation_prior_weight = tuning.translation_prior_weight;
  o.adapt_prior_to_noise = tuning.adapt;
  o.linear_solver = tuning.linear_solver;
  o.first_stage_prior_scale = tuning.first_stage_prior_scale;
  o.attachment_prior_weight = tuning.attachment_prior_weight;
  o.first_stage_exit_scale = tuning.first_stage_exit_scale;
  o.second_stage_min_scale_change = tuning.second_stage_min_scale_change;
  o.min_mean_squared_change_px2 = tuning.min_mean_squared_change_px2;
  o.verbose_log = tuning.verbose;
  o.correct_noise_for_fitted_unknowns = tuning.correct_noise;
  o.free_joints = {"all"};
  o.solve_translation = true;
  return o;
}

// The solve is single-threaded: its thread's CPU time is what it costs, whatever the machine's load.
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e3 * ts.tv_sec + 1e-6 * ts.tv_nsec;
}

// Adam's side is timed in process CPU (core/clock.h), so the Ceres side of its ratio is too.
double process_cpu_ms() { return 1e3 * a3d::process_cpu_seconds(); }

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

// A clip name as a markdown table cell (glTF clip names such as "AnimalArmature|Walk" hold '|').
std::string table_cell(std::string s) {
  for (size_t i = s.find('|'); i != std::string::npos; i = s.find('|', i + 2)) s.replace(i, 1, "\\|");
  return s;
}

std::string arg(int argc, char** argv, const std::string& name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i)
    if (argv[i] == "--" + name) return argv[i + 1];
  return fallback;
}

}  // namespace

int main(int argc, char** argv) {
  spdlog::set_level(spdlog::level::warn);
  const std::string out_path = arg(argc, argv, "out", "");
  const int frames = std::stoi(arg(argc, argv, "frames", "5"));
  const int clips_per_asset = std::stoi(arg(argc, argv, "clips", "3"));
  const int adam_clips = std::stoi(arg(argc, argv, "adam-clips", "1"));
  const std::string which = arg(argc, argv, "assets", "all");
  Tuning tuning;
  tuning.prior_weight = std::stod(arg(argc, argv, "prior", std::to_string(tuning.prior_weight)));
  tuning.translation_prior_weight = std::stod(arg(argc, argv, "translation-prior", std::to_string(tuning.translation_prior_weight)));
  tuning.adapt = arg(argc, argv, "adapt", tuning.adapt ? "1" : "0") == "1";
  tuning.start_at_truth = arg(argc, argv, "start", "rest") == "truth";
  tuning.attachment_prior_weight = std::stod(arg(argc, argv, "attachment-prior", std::to_string(tuning.attachment_prior_weight)));
  tuning.first_stage_exit_scale = std::stod(arg(argc, argv, "first-stage-exit", std::to_string(tuning.first_stage_exit_scale)));
  tuning.second_stage_min_scale_change = std::stod(arg(argc, argv, "second-stage-min-change", std::to_string(tuning.second_stage_min_scale_change)));
  tuning.min_mean_squared_change_px2 = std::stod(arg(argc, argv, "min-mse-change", std::to_string(tuning.min_mean_squared_change_px2)));
  tuning.first_stage_prior_scale = std::stod(arg(argc, argv, "first-stage-prior", std::to_string(tuning.first_stage_prior_scale)));
  tuning.correct_noise = arg(argc, argv, "noise-dof-correction", tuning.correct_noise ? "1" : "0") == "1";
  tuning.verbose = arg(argc, argv, "verbose", "0") == "1";
  if (tuning.verbose) spdlog::set_level(spdlog::level::info);
  {
    const std::string ls = arg(argc, argv, "linear-solver", "");
    if (ls == "sparse") tuning.linear_solver = solve::LinearSolver::kSparseNormalCholesky;
    else if (ls == "dense") tuning.linear_solver = solve::LinearSolver::kDenseNormalCholesky;
    else if (ls == "qr") tuning.linear_solver = solve::LinearSolver::kDenseQr;
    else if (!ls.empty()) { std::fprintf(stderr, "--linear-solver: sparse, dense or qr\n"); return 2; }
  }
  // Profiling aid: every case is solved this many times (the report keeps the first solve's time).
  const int repeat = std::stoi(arg(argc, argv, "repeat", "1"));
  const std::string target_mode = arg(argc, argv, "targets", "representable");
  const std::string cases_path = arg(argc, argv, "cases", "");
  const int solver_runs = std::stoi(arg(argc, argv, "solver-runs", "7"));  // 0 skips the linear-solver table
  std::ofstream cases_csv;
  if (!cases_path.empty()) {
    cases_csv.open(cases_path);
    cases_csv << "asset,clip,t,condition,mpjpe_pct,mpjpe_observed_pct,joints,observed_joints,max_joint_pct,floor_mpjpe_pct,rms_px,median_px,iterations,ms,cpu_ms,noise_px,prior_scale,worst_joint,worst_joint_points,termination,setup_ms,stage1_ms,stage2_ms\n";
  }

  std::vector<std::string> names;
  if (which == "all") {
    names.push_back("sample");
    names.insert(names.end(), kSharedAssets.begin(), kSharedAssets.end());
  } else {
    std::stringstream ss(which);
    for (std::string s; std::getline(ss, s, ',');) names.push_back(s);
  }

  const auto cams = render::reference_views(8, 256);
  std::vector<Case> cases;
  std::ostringstream adam_rows, solver_rows, timing_rows;
  struct AdamRow { double ceres_ms, adam_ms, ceres_cpu_ms, adam_cpu_ms, ceres_to_target_cpu_ms; bool reached; };
  std::vector<AdamRow> adam_summary;

  for (const std::string& name : names) {
    asset::Asset a;
    try {
      a = name == "sample" ? asset::make_sample_asset() : asset::load_asset_file(shared(name));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "skipping %s: %s\n", name.c_str(), e.what());
      continue;
    }
    const asset::Pose rest = asset::rest_pose(a.tree);
    const render::Framing framing = render::rest_framing(a);
    const auto clips = pick_clips(a, clips_per_asset);
    std::fprintf(stderr, "%s: %zu joints, %zu triangles, clips:", name.c_str(), a.skeleton.joints.size(),
                 a.mesh.triangle_count());
    for (auto* c : clips) std::fprintf(stderr, " %s", c->name.c_str());
    std::fprintf(stderr, "\n");
    for (size_t ci = 0; ci < clips.size(); ++ci) {
      const auto* clip = clips[ci];
      for (int f = 0; f < frames; ++f) {
        const float t = clip->start + (f + 0.5f) / frames * clip->duration();
        const asset::Pose clip_frame = asset::sample_clip(a, *clip, t);
        const asset::Pose target = target_mode == "clip" ? clip_frame : solve::representable_pose(a, clip_frame);
        const double floor_pct = solve::pose_error(a, solve::representable_pose(a, clip_frame), clip_frame).mpjpe_pct;
        for (int k = 0; k < 3; ++k) {
          solve::SyntheticOptions so;
          so.noise_px = kConditions[k].noise_px;
          so.outlier_fraction = kConditions[k].outliers;
          so.seed = static_cast<uint32_t>(1000 * ci + 10 * f + k + 1);
          const auto views = solve::synthesize_correspondences(a, framing, cams, rest, target, so);
          solve::SolveInput in{&a, framing, views, tuning.start_at_truth ? &target : nullptr};
          Case c;
          c.asset = name;
          c.clip = clip->name;
          c.time = t;
          c.condition = k;
          c.joints = static_cast<int>(a.skeleton.joints.size());
          for (const auto& v : views) c.correspondences += static_cast<int>(v.correspondences.size());
          try {
            const double cpu0 = thread_cpu_ms();
            c.result = solve::solve_pose(in, recovery_options(tuning));
            c.cpu_ms = thread_cpu_ms() - cpu0;
            for (int rep = 1; rep < repeat; ++rep) solve::solve_pose(in, recovery_options(tuning));
          } catch (const std::exception& e) {
            std::fprintf(stderr, "  %s t=%.3f %s: solve failed: %s\n", clip->name.c_str(), t, kConditions[k].name, e.what());
            continue;
          }
          c.error = solve::pose_error(a, c.result.pose, target, views);
          if (cases_csv.is_open()) {
            const auto js = asset::joint_positions(a, c.result.pose), jt = asset::joint_positions(a, target);
            std::vector<bool> deforming(js.size(), false);
            for (size_t v = 0; v < a.mesh.vertex_count(); ++v)
              for (int i = 0; i < a.mesh.influences; ++i)
                if (a.mesh.weights[v][i] > 0) deforming[a.mesh.joints[v][i]] = true;
            size_t worst = 0;
            for (size_t j = 0; j < js.size(); ++j)
              if (deforming[j] && (!deforming[worst] || (js[j] - jt[j]).norm() > (js[worst] - jt[worst]).norm())) worst = j;
            // Correspondences whose triangle is skinned by the worst joint or one of its descendants.
            int points = 0;
            for (const auto& v : views)
              for (const auto& cr : v.correspondences) {
                bool hit = false;
                for (int k = 0; k < 3 && !hit; ++k) {
                  const uint32_t vi = a.mesh.indices[3 * cr.point.triangle + k];
                  for (int i = 0; i < a.mesh.influences && !hit; ++i) {
                    if (a.mesh.weights[vi][i] <= 0) continue;
                    for (int j = a.mesh.joints[vi][i]; j >= 0 && !hit; j = a.skeleton.joints[j].parent)
                      hit = j == static_cast<int>(worst);
                  }
                }
                points += hit;
              }
            cases_csv << fmt::format("{},{},{:.3f},{},{:.3f},{:.3f},{},{},{:.3f},{:.3f},{:.3f},{:.3f},{},{:.1f},{:.1f},{:.3f},{:.4g},{},{},\"{}\",{:.2f},{:.2f},{:.2f}\n", name, clip->name, t,
                                     k, c.error.mpjpe_pct, c.error.mpjpe_observed_pct, c.error.joints, c.error.observed_joints,
                                     c.error.max_joint_pct, floor_pct, c.result.after.rms_px,
                                     c.result.after.median_px, c.result.iterations, 1e3 * c.result.time_s, c.cpu_ms,
                                     c.result.estimated_noise_px, c.result.prior_scale,
                                     a.skeleton.joints[worst].name, points, c.result.termination.substr(0, 40),
                                     1e3 * c.result.setup_s, 1e3 * c.result.stage_s[0], 1e3 * c.result.stage_s[1]);
          }

          // Adam on the first frame of the first clips, noisy correspondences (both optimisers
          // can reach the same least-squares-level error there).
          if (static_cast<int>(ci) < adam_clips && f == 0 && k != 2) {
            const double threshold = std::max(c.result.after.rms_px, k == 0 ? 0.1 : 0.0);
            // The learning rate that reaches the target first in CPU time (the steadier clock);
            // its wall time is reported beside.
            double best_ms = -1, best_cpu_ms = -1, best_lr = 0, best_rms = 0;
            bool reached = false;
            for (double lr : {1e-2, 3e-2}) {
              solve::AdamOptions ao;
              ao.free_joints = {"all"};
              ao.solve_translation = true;
              ao.learning_rate = lr;
              ao.max_iterations = 3000;
              ao.max_time_s = 8;
              ao.stop_at_rms_px = threshold;
              const auto ar = solve::adam_baseline(in, ao);
              const double ms = 1e3 * (ar.reached_target ? ar.time_to_target_s : ar.time_s);
              const double cpu_ms = 1e3 * (ar.reached_target ? ar.cpu_time_to_target_s : ar.cpu_time_s);
              const bool better = (ar.reached_target && (!reached || cpu_ms < best_cpu_ms)) || best_cpu_ms < 0 ||
                                  (!reached && !ar.reached_target && ar.best_rms_px < best_rms);
              if (better) best_ms = ms, best_cpu_ms = cpu_ms, best_lr = lr, best_rms = ar.best_rms_px, reached = ar.reached_target;
            }
            // The solve is deterministic and takes milliseconds, so one run is at the mercy of a
            // single scheduler tick on a loaded machine: the median of 5 runs, wall and CPU.
            std::vector<double> ceres_wall, ceres_cpu;
            for (int rep = 0; rep < 5; ++rep) {
              const double cpu0 = process_cpu_ms();
              const auto r = solve::solve_pose(in, recovery_options(tuning));
              ceres_cpu.push_back(process_cpu_ms() - cpu0);
              ceres_wall.push_back(1e3 * r.time_s);
            }
            const double ceres_ms = percentile(ceres_wall, 0.5), ceres_cpu_ms = percentile(ceres_cpu, 0.5);
            // Ceres to the same error as Adam: the same solve with the same stopping rule Adam
            // has (stop once the reprojection rms is at most the target). For noisy data the
            // target is the full solve's own final rms, so this is the full solve unless an
            // earlier iterate was already there; for exact data it stops at 0.1 px.
            std::vector<double> to_target_cpu;
            for (int rep = 0; rep < 5; ++rep) {
              solve::SolveOptions o = recovery_options(tuning);
              o.stop_at_rms_px = threshold;
              const double cpu0 = process_cpu_ms();
              const auto r = solve::solve_pose(in, o);
              to_target_cpu.push_back(process_cpu_ms() - cpu0);
              if (r.after.rms_px > threshold)
                std::fprintf(stderr, "  %s: Ceres with the stop rule ended at %.4f px > target %.4f px\n",
                             name.c_str(), r.after.rms_px, threshold);
            }
            const double ceres_to_target_cpu_ms = percentile(to_target_cpu, 0.5);
            adam_rows << fmt::format("| {} | {} | {:.2f} | {} | {:.3f} | {:.1f} | {:.1f} | {:.1f} | {} | {} {:.1f} | {:.1f} | {:.3f} | {}{:.0f}× | {}{:.0f}× | {}{:.0f}× |\n",
                                     name, table_cell(clip->name), t, kConditions[k].name, threshold, ceres_ms, ceres_cpu_ms,
                                     ceres_to_target_cpu_ms, fmt::format("{:g}", best_lr), reached ? "" : "not reached in", best_ms, best_cpu_ms,
                                     best_rms, reached ? "" : "> ", best_ms / ceres_ms, reached ? "" : "> ",
                                     best_cpu_ms / ceres_cpu_ms, reached ? "" : "> ", best_cpu_ms / ceres_to_target_cpu_ms);
            adam_summary.push_back({ceres_ms, best_ms, ceres_cpu_ms, best_cpu_ms, ceres_to_target_cpu_ms, reached});
          }
          cases.push_back(std::move(c));
        }
      }
    }
  }

  // Linear-solver choice on the largest rig (50 joints, 8 views, 50 correspondences per view).
  if (solver_runs > 0) try {
    const asset::Asset horse = asset::load_asset_file(shared("assets/quaternius/Horse.glb"));
    const asset::Pose rest = asset::rest_pose(horse.tree);
    const render::Framing framing = render::rest_framing(horse);
    const auto* clip = asset::find_clip(horse, "Gallop");
    const asset::Pose target = asset::sample_clip(horse, *clip, clip->start + 0.3f * clip->duration());
    solve::SyntheticOptions so;
    so.noise_px = 2;
    const auto views = solve::synthesize_correspondences(horse, framing, cams, rest, target, so);
    const solve::SolveInput in{&horse, framing, views, nullptr};
    const std::pair<const char*, solve::LinearSolver> solvers[] = {
        {"DENSE_NORMAL_CHOLESKY", solve::LinearSolver::kDenseNormalCholesky},
        {"DENSE_QR", solve::LinearSolver::kDenseQr},
        {"SPARSE_NORMAL_CHOLESKY", solve::LinearSolver::kSparseNormalCholesky}};
    for (const auto& [label, ls] : solvers) {
      std::vector<double> ms, cpu;
      solve::SolveResult r;
      for (int rep = 0; rep < solver_runs; ++rep) {
        solve::SolveOptions o = recovery_options(tuning);
        o.linear_solver = ls;
        const double cpu0 = thread_cpu_ms();
        r = solve::solve_pose(in, o);
        cpu.push_back(thread_cpu_ms() - cpu0);
        ms.push_back(1e3 * r.time_s);
      }
      solver_rows << fmt::format("| {} | {:.1f} | {:.1f} | {:.1f} | {} | {:.3f} |\n", label, percentile(ms, 0.5),
                                 *std::min_element(ms.begin(), ms.end()), percentile(cpu, 0.5), r.iterations,
                                 r.after.rms_px);
    }
  } catch (const std::exception& e) {
    solver_rows << "| (Horse.glb not available: " << e.what() << ") | | | | |\n";
  }

  // Report.
  std::ostringstream md;
  md << "# Pose solve: ground-truth recovery (issue 4)\n\n";
  md << "Produced by `bench_solve_recovery`. Per case: a clip frame is the target pose; 50 surface points per view "
        "under random foreground pixels of the rest-pose render (CPU z-buffer), kept where also visible in the "
        "target pose, are projected in the target pose (8 reference views, 256 px); then 2 px Gaussian noise; then "
        "20 % of targets replaced by random pixels of the target mask. Solve from the rest pose, free joints "
        "`all` + per-root translations, Cauchy loss 4 px, 1 thread, "
     << fmt::format("linear solver {}, rotation prior {:g}, translation prior {:g}, IK-root attachment prior {:g}, "
                    "noise-adaptive second stage {} (first stage ends once the residuals imply a prior scale below {:g}; "
                    "second skipped when its scale is within ×{:g} of the first's; every stage ends once a step moves the "
                    "mean squared error by < {:g} px²). Targets: {}. ",
                    tuning.linear_solver == solve::LinearSolver::kAuto
                        ? "auto (dense normal Cholesky up to 120 unknowns, else SPARSE_NORMAL_CHOLESKY)"
                        : tuning.linear_solver == solve::LinearSolver::kDenseQr          ? "DENSE_QR"
                        : tuning.linear_solver == solve::LinearSolver::kDenseNormalCholesky ? "DENSE_NORMAL_CHOLESKY"
                                                                                            : "SPARSE_NORMAL_CHOLESKY",
                    tuning.prior_weight, tuning.translation_prior_weight, tuning.attachment_prior_weight,
                    tuning.adapt ? "on" : "off", tuning.first_stage_exit_scale, tuning.second_stage_min_scale_change,
                    tuning.min_mean_squared_change_px2, target_mode == "clip" ? "the clip frames as sampled"
                                          : "the clip frames as the solve can express them (solve::representable_pose: "
                                            "non-root bones keep their rest translation and scale)")
     << "MPJPE and vertex error in % of the rest bounding-box diagonal (joints that carry skin weight); "
        "'observed' counts only joints that skin the triangle of at least one correspondence. Times: wall "
        "clock and the solving thread's CPU time (Adam rows: process CPU time).\n\n";
  {
    std::ifstream load("/proc/loadavg");
    std::string l1;
    load >> l1;
    md << fmt::format("Machine: {} hardware threads, 1-minute load average {} when the report was written "
                      "(timings on a shared, loaded machine are pessimistic).\n\n",
                      std::thread::hardware_concurrency(), l1.empty() ? "?" : l1);
  }
  md << "## Summary per condition (target beside measured)\n\n";
  md << "| condition | cases | target | frames meeting it | same, observed joints | median MPJPE % | p90 MPJPE % | max MPJPE % | "
        "median vertex err % | median final rms px | median final median px | median wall ms | p90 wall ms | median CPU ms | p90 CPU ms | median iterations |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (int k = 0; k < 3; ++k) {
    std::vector<double> mp, ve, px, med, ms, cpu, its;
    int ok = 0, ok_observed = 0;
    for (const Case& c : cases) {
      if (c.condition != k) continue;
      med.push_back(c.result.after.median_px);
      mp.push_back(c.error.mpjpe_pct);
      ve.push_back(c.error.mean_vertex_pct);
      px.push_back(c.result.after.rms_px);
      ms.push_back(1e3 * c.result.time_s);
      its.push_back(c.result.iterations);
      cpu.push_back(c.cpu_ms);
      ok += c.error.mpjpe_pct <= kConditions[k].target_mpjpe_pct;
      ok_observed += c.error.mpjpe_observed_pct <= kConditions[k].target_mpjpe_pct;
    }
    md << fmt::format("| {} | {} | MPJPE ≤ {} % on ≥ 90 % | {:.1f} % | {:.1f} % | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {:.1f} | {:.1f} | {:.1f} | {:.1f} | {:.0f} |\n",
                      kConditions[k].name, mp.size(), kConditions[k].target_mpjpe_pct,
                      mp.empty() ? 0.0 : 100.0 * ok / mp.size(), mp.empty() ? 0.0 : 100.0 * ok_observed / mp.size(),
                      percentile(mp, 0.5), percentile(mp, 0.9),
                      mp.empty() ? 0.0 : *std::max_element(mp.begin(), mp.end()), percentile(ve, 0.5),
                      percentile(px, 0.5), percentile(med, 0.5), percentile(ms, 0.5), percentile(ms, 0.9),
                      percentile(cpu, 0.5), percentile(cpu, 0.9), percentile(its, 0.5));
  }
  md << "\n## Per asset and condition\n\n| asset | joints | condition | frames | ≤ target | ≤ target, observed joints | median MPJPE % | max MPJPE % | "
        "median vertex % | median rms px | median wall ms | median CPU ms | max CPU ms |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const std::string& name : names) {
    for (int k = 0; k < 3; ++k) {
      std::vector<double> mp, ve, px, ms, cpu;
      int ok = 0, ok_observed = 0, joints = 0;
      for (const Case& c : cases) {
        if (c.asset != name || c.condition != k) continue;
        mp.push_back(c.error.mpjpe_pct);
        ve.push_back(c.error.mean_vertex_pct);
        px.push_back(c.result.after.rms_px);
        ms.push_back(1e3 * c.result.time_s);
        cpu.push_back(c.cpu_ms);
        ok += c.error.mpjpe_pct <= kConditions[k].target_mpjpe_pct;
        ok_observed += c.error.mpjpe_observed_pct <= kConditions[k].target_mpjpe_pct;
        joints = c.joints;
      }
      if (mp.empty()) continue;
      md << fmt::format("| {} | {} | {} | {} | {} | {} | {:.3f} | {:.3f} | {:.3f} | {:.3f} | {:.1f} | {:.1f} | {:.1f} |\n", name, joints,
                        kConditions[k].name, mp.size(), ok, ok_observed, percentile(mp, 0.5), *std::max_element(mp.begin(), mp.end()),
                        percentile(ve, 0.5), percentile(px, 0.5), percentile(ms, 0.5), percentile(cpu, 0.5),
                        *std::max_element(cpu.begin(), cpu.end()));
    }
  }
  md << "\n## Adam baseline (reference optimiser) to the same reprojection error, same run\n\n"
        "Adam on the mean squared pixel error through the same skinning, identity quaternions, libtorch autograd, "
        "1 thread, best of learning rates {1e-2, 3e-2} by CPU time to the target (3e-3 was slower in trial runs), ≤ 3000 iterations / 8 s. Target = Ceres' final rms "
        "(perfect case: at least 0.1 px, since Ceres reaches ~0). Ceres times: median of 5 runs of the same solve: the full "
        "solve (to Ceres' own convergence, ~0.001 px on exact data), and the solve to the target (the same stopping rule as Adam's: "
        "end once the reprojection rms is at most the target). CPU = process CPU time. Target ≥ 20× faster to the same error "
        "(last column); the full-solve ratios are the conservative bound.\n\n"
        "| asset | clip | t | condition | target rms px | Ceres wall ms | Ceres CPU ms | Ceres CPU ms to target | Adam lr | Adam wall ms | Adam CPU ms | Adam best rms px | Adam/Ceres wall, full solve | Adam/Ceres CPU, full solve | Adam/Ceres CPU, same error |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
     << adam_rows.str();
  if (!adam_summary.empty()) {
    std::vector<double> ratios, cpu_ratios, same_error_ratios;
    int reached = 0, wall_20 = 0, cpu_20 = 0, same_error_20 = 0;
    for (const auto& r : adam_summary) {
      ratios.push_back(r.adam_ms / r.ceres_ms), cpu_ratios.push_back(r.adam_cpu_ms / r.ceres_cpu_ms), reached += r.reached;
      same_error_ratios.push_back(r.adam_cpu_ms / r.ceres_to_target_cpu_ms);
      wall_20 += ratios.back() >= 20, cpu_20 += cpu_ratios.back() >= 20, same_error_20 += same_error_ratios.back() >= 20;
    }
    md << fmt::format("\nAdam reached the target in {} of {} cases (a ratio is a lower bound where it did not). "
                      "Wall time: median Adam/Ceres {:.0f}×, minimum {:.0f}×, ≥ 20× in {} of {}. "
                      "CPU time: median {:.0f}×, minimum {:.0f}×, ≥ 20× in {} of {}. "
                      "**CPU time to the same error: median {:.0f}×, minimum {:.0f}×, ≥ 20× in {} of {}.**\n",
                      reached, adam_summary.size(), percentile(ratios, 0.5), *std::min_element(ratios.begin(), ratios.end()),
                      wall_20, ratios.size(), percentile(cpu_ratios, 0.5),
                      *std::min_element(cpu_ratios.begin(), cpu_ratios.end()), cpu_20, cpu_ratios.size(),
                      percentile(same_error_ratios, 0.5),
                      *std::min_element(same_error_ratios.begin(), same_error_ratios.end()), same_error_20,
                      same_error_ratios.size());
  }
  md << "\n## Linear solver (Horse.glb: 50 joints, 8 views, 50 correspondences/view, 2 px noise)\n\n"
        "| linear solver | median wall ms (" << solver_runs << " runs) | min wall ms | median CPU ms | iterations | final rms px |\n|---|---|---|---|---|---|\n"
     << solver_rows.str();
  const std::string text = md.str();
  std::fputs(text.c_str(), stdout);
  if (!out_path.empty()) {
    std::ofstream(out_path) << text;
  }
  return 0;
}
