// How far the target-image job poses the shared assets, with a known answer: for every clip of
// every animated shared asset at given fractions of its length, the targets are the renderer's
// images of that clip frame, matched by the classical matcher (never projected ground truth) and
// solved. The single-pass tail (refine.max_rounds = 0) and the refined tail run on the same frame,
// one after the other, so their rows are side by side in one run.
//
// Errors are mean joint position errors as % of the rest-pose bounding-box diagonal, against the
// frame three ways (pipeline/evaluation.h): the raw frame, the frame without its bone translations
// (representable_pose) and the representable pose nearest the frame (nearest_representable_pose,
// the closest any solve of a rotation per joint and root translations can come). The tables are
// given against the last two. The clips are only the targets: nothing of them is used as a start,
// a prior or a candidate.
//
//   bench_pose_quality [--shared DIR] [--assets a.glb,b.glb] [--fractions 0.25,0.5,0.75]
//                      [--views 8] [--size 256] [--rounds N] [--limit N] [--out DIR]
//                      [--stride K] [--single 0|1]
//   variations of the refined job: [--translation 0|1] [--free-joints all|all_but_root|...]
//                      [--rolled-starts 0|1] [--poor-overlap IOU] [--attachments-on-rest 0|1]
//                      [--accumulate 0|1] [--choice silhouette|evidence|image] [--silhouette 0|1]
//                      [--silhouette-confidence C]
//                      [--margin IOU] [--loss-scales 8,3]
//
// --out DIR writes report.md (the tables), frames.json (every frame, both tails) and the contact
// sheets of the three largest recovered articulations and of the three worst frames.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/clock.h"
#include "core/error.h"
#include "pipeline/target_mode.h"
#include "pipeline/evaluation.h"
#include "solve/recovery.h"

using namespace a3d;

namespace {

const std::vector<std::string> kAssets = {
    "khronos/Fox.glb",     "khronos/CesiumMan.glb", "khronos/RiggedFigure.glb", "quaternius/Horse.glb",
    "quaternius/Deer.glb", "quaternius/ShibaInu.glb", "quaternius/Fox.glb",     "quaternius/Alpaca.glb",
    "quaternius/Sheep.glb", "quaternius/Chicken.glb", "quaternius/Frog.glb",    "sketchfab/phoenix_bird.glb"};

std::string arg(int argc, char** argv, const char* name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i)
    if (std::strcmp(argv[i], name) == 0) return argv[i + 1];
  return fallback;
}

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

struct Outcome {
  bool ran = false;  // --single 0 leaves the single pass unrun
  bool failed = false;
  std::string error;
  double mpjpe = 0, vertex = 0;                  // against the frame without its bone translations
  double nearest_mpjpe = 0, nearest_vertex = 0;  // against the nearest representable pose
  double raw_mpjpe = 0, raw_vertex = 0;          // against the raw clip frame
  double wall_s = 0;
  double stretch = 0;  // pipeline::max_edge_stretch_percent of the solved pose
  int rounds = 0, chosen_round = 0;
  std::string chosen_start;  // the kept round's alternative start, "" = the main chain
  size_t correspondences = 0;
  cv::Mat sheet;
};

struct Frame {
  std::string asset, clip;
  float time = 0;
  double rest = 0, raw_rest = 0, nearest_rest = 0;  // the rest pose's error
  double floor = 0;  // the nearest representable pose's own error against the raw frame
  Outcome single, refined;
};

Outcome run_job(render::Renderer& renderer, const asset::Asset& asset, const std::vector<keypoints::TargetView>& targets,
                const pipeline::ArticulateOptions& options, const pipeline::ClipReferences& references, bool keep_sheet) {
  Outcome o;
  o.ran = true;
  const double t0 = wall_seconds();
  try {
    const auto result = pipeline::articulate_to_targets(renderer, asset, targets, options);
    const pipeline::ClipErrors e = pipeline::clip_errors(asset, result.pose, references);
    o.mpjpe = e.representable.mpjpe_percent;
    o.vertex = e.representable.vertex_percent;
    o.nearest_mpjpe = e.nearest.mpjpe_percent;
    o.nearest_vertex = e.nearest.vertex_percent;
    o.raw_mpjpe = e.raw.mpjpe_percent;
    o.raw_vertex = e.raw.vertex_percent;
    o.stretch = pipeline::max_edge_stretch_percent(asset, result.pose);
    o.rounds = static_cast<int>(result.rounds.size());
    o.chosen_round = result.chosen_round;
    if (result.chosen_round >= 0) o.chosen_start = result.rounds.at(static_cast<size_t>(result.chosen_round)).start;
    o.correspondences = result.correspondences.total_pairs();
    if (keep_sheet) o.sheet = result.contact_sheet;
  } catch (const Error& e) {
    o.failed = true;
    o.error = e.what();
  }
  o.wall_s = wall_seconds() - t0;
  return o;
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = p * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  return i + 1 < v.size() ? v[i] + (pos - i) * (v[i + 1] - v[i]) : v.back();
}

// Against the nearest representable pose (`nearest`) or the frame without its bone translations.
// "Worse than rest" counts every frame whose error exceeds the rest pose's, and, in brackets,
// those by more than 0.1 % of the diagonal.
std::string table(const std::vector<Frame>& frames, bool large_only, bool nearest) {
  std::string out =
      "| tail | frames | ≤ 1 % | ≤ 2 % | median | p90 | worse than rest (by > 0.1 %) | torn (an edge > 10 %) | failed "
      "| wall median / max s |\n"
      "|---|---|---|---|---|---|---|---|---|---|\n";
  for (int which = 0; which < 2; ++which) {
    std::vector<double> errors, walls;
    int le1 = 0, le2 = 0, worse = 0, clearly_worse = 0, torn = 0, failed = 0, n = 0;
    for (const auto& f : frames) {
      const double rest = nearest ? f.nearest_rest : f.rest;
      if (large_only && rest <= 3.0) continue;
      const Outcome& o = which == 0 ? f.single : f.refined;
      if (!o.ran) continue;
      ++n;
      walls.push_back(o.wall_s);
      if (o.failed) {
        ++failed;
        continue;
      }
      const double error = nearest ? o.nearest_mpjpe : o.mpjpe;
      errors.push_back(error);
      le1 += error <= 1.0;
      le2 += error <= 2.0;
      worse += error > rest;
      clearly_worse += error > rest + 0.1;
      torn += o.stretch > 10.0;
    }
    if (n == 0) continue;
    const auto pct = [&](int k) { return n ? fmt::format("{} ({:.0f} %)", k, 100.0 * k / n) : std::string("0"); };
    out += fmt::format("| {} | {} | {} | {} | {:.2f} % | {:.2f} % | {} ({}) | {} | {} | {:.2f} / {:.2f} |\n",
                       which == 0 ? "single pass" : "refined", n, pct(le1), pct(le2), percentile(errors, 0.5),
                       percentile(errors, 0.9), worse, clearly_worse, torn, failed, percentile(walls, 0.5),
                       walls.empty() ? 0.0 : *std::max_element(walls.begin(), walls.end()));
  }
  return out;
}

void write_sheet(const std::string& dir, const std::string& name, const cv::Mat& rgb) {
  if (rgb.empty()) return;
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  cv::imwrite(dir + "/" + name + ".png", bgr);
}

std::string slug(const std::string& s) {
  std::string out;
  for (char c : s) out += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const char* env_shared = std::getenv("A3D_SHARED_DIR");
    const std::string shared = arg(argc, argv, "--shared", env_shared ? env_shared : "../shared");
    const auto assets = split(arg(argc, argv, "--assets", ""));
    const auto fractions_s = split(arg(argc, argv, "--fractions", "0.25,0.5,0.75"));
    const int limit = std::stoi(arg(argc, argv, "--limit", "0"));
    const std::string out_dir = arg(argc, argv, "--out", "");
    pipeline::ArticulateOptions options;
    options.views = std::stoi(arg(argc, argv, "--views", "8"));
    options.image_size = std::stoi(arg(argc, argv, "--size", "256"));
    // "single pass" is the tail as it was before the refinement (one solve against the rest-pose
    // renders, root fixed in place); "refined" is today's default job.
    pipeline::ArticulateOptions single = options, refined = options;
    single.refine.max_rounds = 0;
    single.solve.solve_translation = false;
    single.solve.free_joints = {"all_but_root"};
    refined.refine.max_rounds = std::stoi(arg(argc, argv, "--rounds", std::to_string(refined.refine.max_rounds)));
    // Solve-model switches for both tails (to measure a default before changing it).
    // Variations of the refined job, to measure a default before changing it.
    const std::string translation = arg(argc, argv, "--translation", "");
    if (!translation.empty()) refined.solve.solve_translation = translation == "1";
    const std::string free_joints = arg(argc, argv, "--free-joints", "");
    if (!free_joints.empty()) refined.solve.free_joints = split(free_joints);
    const std::string rolled = arg(argc, argv, "--rolled-starts", "");
    if (!rolled.empty()) refined.refine.rolled_starts = rolled == "1";
    const std::string attachments_on_rest = arg(argc, argv, "--attachments-on-rest", "");
    if (!attachments_on_rest.empty()) refined.solve.attachments_on_rest = attachments_on_rest == "1";
    const std::string poor_overlap = arg(argc, argv, "--poor-overlap", "");
    if (!poor_overlap.empty()) refined.refine.poor_overlap = std::stod(poor_overlap);
    const std::string accumulate = arg(argc, argv, "--accumulate", "");
    if (!accumulate.empty()) refined.refine.accumulate = accumulate == "1";
    const std::string choice = arg(argc, argv, "--choice", "");
    if (!choice.empty())
      refined.refine.choice = choice == "silhouette" ? pipeline::RefineOptions::Choice::kSilhouette
                              : choice == "image"    ? pipeline::RefineOptions::Choice::kImage
                                                     : pipeline::RefineOptions::Choice::kEvidence;
    const std::string silhouette = arg(argc, argv, "--silhouette", "");
    if (!silhouette.empty()) refined.refine.silhouette = silhouette == "1";
    const std::string rounds_choice = arg(argc, argv, "--silhouette-confidence", "");
    if (!rounds_choice.empty()) refined.refine.silhouette_pairs.confidence = std::stof(rounds_choice);
    const std::string margin = arg(argc, argv, "--margin", "");
    if (!margin.empty()) refined.refine.silhouette_margin = std::stod(margin);
    const std::string loss_scales = arg(argc, argv, "--loss-scales", "");
    if (!loss_scales.empty()) {
      refined.refine.loss_scales_px.clear();
      for (const auto& v : split(loss_scales)) refined.refine.loss_scales_px.push_back(std::stod(v));
    }
    const int stride = std::max(1, std::stoi(arg(argc, argv, "--stride", "1")));
    const bool skip_single = arg(argc, argv, "--single", "1") == "0";
    int candidate_frames = 0;
    spdlog::set_level(spdlog::level::warn);

    auto renderer = render::Renderer::create({});
    std::vector<Frame> frames;
    struct Named {
      std::string name;
      asset::Asset asset;
    };
    std::vector<Named> loaded;
    // --assets none: only the demo's sit frame.
    for (const auto& rel : assets.empty() ? kAssets : assets)
      if (rel != "none") loaded.push_back({rel, asset::load_asset_file(shared + "/assets/" + rel)});
    loaded.push_back({"sample (demo)", asset::make_sample_asset()});

    const double t_start = wall_seconds();
    for (const auto& [name, asset] : loaded) {
      const bool demo = name == "sample (demo)";
      for (const auto& clip : asset.clips) {
        std::vector<float> times;
        if (demo) {
          if (clip.name != "sit") continue;
          times = {1.0f};  // scripts/demo's sit frame
        } else {
          for (const auto& f : fractions_s) times.push_back(clip.start + std::stof(f) * (clip.end - clip.start));
        }
        for (float t : times) {
          if (limit > 0 && static_cast<int>(frames.size()) >= limit && !demo) break;
          if (!demo && candidate_frames++ % stride != 0) continue;
          Frame f;
          f.asset = name;
          f.clip = clip.name;
          f.time = std::round(t * 1000.0f) / 1000.0f;
          const pipeline::ClipReferences references =
              pipeline::clip_references(asset, pipeline::clip_pose(asset, clip.name, f.time));
          const pipeline::ClipErrors at_rest = pipeline::clip_errors(asset, asset::rest_pose(asset.tree), references);
          f.rest = at_rest.representable.mpjpe_percent;
          f.raw_rest = at_rest.raw.mpjpe_percent;
          f.nearest_rest = at_rest.nearest.mpjpe_percent;
          f.floor = at_rest.floor.mpjpe_percent;
          const auto targets = pipeline::render_clip_targets(*renderer, asset, clip.name, f.time, options);
          if (!skip_single) f.single = run_job(*renderer, asset, targets, single, references, false);
          f.refined = run_job(*renderer, asset, targets, refined, references, !out_dir.empty());
          std::printf("%-26s %-34s %7.3f  rest %6.2f|%6.2f %%  single %6.2f|%6.2f %% (%5.2f s)  refined %6.2f|%6.2f %% (%5.2f s, round %d of %d)%s\n",
                      name.c_str(), clip.name.c_str(), f.time, f.rest, f.nearest_rest, f.single.mpjpe,
                      f.single.nearest_mpjpe, f.single.wall_s, f.refined.mpjpe, f.refined.nearest_mpjpe,
                      f.refined.wall_s, f.refined.chosen_round, f.refined.rounds - 1,
                      f.single.failed || f.refined.failed ? "  FAILED" : "");
          std::fflush(stdout);
          frames.push_back(std::move(f));
        }
      }
    }

    std::vector<Frame> benchmark_frames;
    const Frame* demo_frame = nullptr;
    for (const auto& f : frames) {
      if (f.asset == "sample (demo)") demo_frame = &f;
      else benchmark_frames.push_back(f);
    }
    std::string report = fmt::format(
        "{} frames of {} assets, {} views at {} px, refined tail: up to {} rounds; {:.0f} s in all\n\n"
        "All frames, against the nearest representable pose:\n\n{}\n"
        "Frames more than 3 % from rest (nearest representable pose):\n\n{}\n"
        "All frames, against the frame without its bone translations:\n\n{}\n"
        "Frames more than 3 % from rest (frame without its bone translations):\n\n{}\n",
        benchmark_frames.size(), loaded.size() - 1, options.views, options.image_size, refined.refine.max_rounds,
        wall_seconds() - t_start, table(benchmark_frames, false, true), table(benchmark_frames, true, true),
        table(benchmark_frames, false, false), table(benchmark_frames, true, false));
    if (demo_frame)
      report += fmt::format("The demo's sit frame (sample, sit@1.0): rest {:.2f} %, single pass {:.2f} %, refined {:.2f} %\n",
                            demo_frame->nearest_rest, demo_frame->single.nearest_mpjpe, demo_frame->refined.nearest_mpjpe);
    std::printf("\n%s", report.c_str());

    if (!out_dir.empty()) {
      std::filesystem::create_directories(out_dir);
      std::ofstream(out_dir + "/report.md") << report;
      nlohmann::json j = nlohmann::json::array();
      for (const auto& f : frames) {
        auto outcome = [](const Outcome& o) {
          return nlohmann::json{{"failed", o.failed}, {"error", o.error}, {"mpjpe_percent", o.mpjpe},
                                {"vertex_percent", o.vertex}, {"nearest_mpjpe_percent", o.nearest_mpjpe},
                                {"nearest_vertex_percent", o.nearest_vertex}, {"raw_mpjpe_percent", o.raw_mpjpe},
                                {"raw_vertex_percent", o.raw_vertex}, {"stretch_percent", o.stretch}, {"wall_s", o.wall_s}, {"rounds", o.rounds},
                                {"chosen_round", o.chosen_round}, {"chosen_start", o.chosen_start},
                                {"correspondences", o.correspondences}};
        };
        j.push_back({{"asset", f.asset}, {"clip", f.clip}, {"time", f.time}, {"rest_mpjpe_percent", f.rest},
                     {"raw_rest_mpjpe_percent", f.raw_rest}, {"nearest_rest_mpjpe_percent", f.nearest_rest},
                     {"nearest_floor_mpjpe_percent", f.floor}, {"single", outcome(f.single)},
                     {"refined", outcome(f.refined)}});
      }
      std::ofstream(out_dir + "/frames.json") << j.dump(1) << "\n";
      // Contact sheets: the three largest articulations the refined tail recovered to ≤ 2 %, and
      // the three frames it left worst.
      std::vector<const Frame*> by_rest, by_error;
      for (const auto& f : benchmark_frames) {
        if (!f.refined.failed && f.refined.nearest_mpjpe <= 2.0) by_rest.push_back(&f);
        if (!f.refined.failed) by_error.push_back(&f);
      }
      std::sort(by_rest.begin(), by_rest.end(), [](auto a, auto b) { return a->nearest_rest > b->nearest_rest; });
      std::sort(by_error.begin(), by_error.end(),
                [](auto a, auto b) { return a->refined.nearest_mpjpe > b->refined.nearest_mpjpe; });
      for (size_t i = 0; i < 3 && i < by_rest.size(); ++i)
        write_sheet(out_dir, fmt::format("recovered_{}_{}_{}", i, slug(by_rest[i]->asset), slug(by_rest[i]->clip)),
                    by_rest[i]->refined.sheet);
      for (size_t i = 0; i < 3 && i < by_error.size(); ++i)
        write_sheet(out_dir, fmt::format("worst_{}_{}_{}", i, slug(by_error[i]->asset), slug(by_error[i]->clip)),
                    by_error[i]->refined.sheet);
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_pose_quality: %s\n", e.what());
    return 1;
  }
}
