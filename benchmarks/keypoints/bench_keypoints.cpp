// Keypoint stage timings on render → animation-frame pairs of the embedded sample asset (8 views,
// 256 px): per-view time of each method, matches per view and the inlier ratio (within 3 px of the
// true position known from both renders' surface buffers). The SuperAnimal and feature networks run
// on seeded random weights (a contract-sized fixture; the tiny MVDream config, and the full-size one
// from a model directory), so their matches mean nothing; the full-size feature pass's time is real.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>

#include "asset/gltf_io.h"
#include "asset/sample.h"
#include "core/clock.h"
#include "core/peak_rss.h"
#include "diffusion/model.h"
#include "diffusion/torch_threads.h"
#include "diffusion/weights.h"
#include "keypoints/classical.h"
#include "keypoints/features_torch.h"
#include "keypoints/superanimal.h"
#include "keypoints/texture_twins.h"
#include "pipeline/evaluation.h"
#include "pipeline/tail.h"
#include "pipeline/text_mode.h"
#include "render_pairs.h"
#include "support/test_support.h"

namespace {
using namespace a3d;

const test::RenderPair& sample_pair() {
  static std::unique_ptr<render::Renderer> renderer = render::Renderer::create();
  static test::RenderPair pair = test::make_render_pair(*renderer, asset::make_sample_asset(), "walk", 0.25f);
  return pair;
}

// Render → animation-frame pairs of the textured assets (plus the sample, whose texture is
// procedural). Untextured assets (the Quaternius flat-colour animals, RiggedFigure) give no
// features to match and are not in the classical matcher's scope.
struct PairSpec {
  const char* label;
  const char* asset;  // "" = embedded sample, else a path under shared/assets
  const char* clip;
  float time;
};
constexpr PairSpec kPairs[] = {
    {"sample walk 0.25", "", "walk", 0.25f},
    {"sample walk 0.5", "", "walk", 0.5f},
    {"sample sit 0.5", "", "sit", 0.5f},
    {"khronos Fox Walk 0.3", "khronos/Fox.glb", "Walk", 0.3f},
    {"khronos Fox Run 0.6", "khronos/Fox.glb", "Run", 0.6f},
    {"khronos Fox Survey 1.5", "khronos/Fox.glb", "Survey", 1.5f},
    {"CesiumMan 0.6", "khronos/CesiumMan.glb", "", 0.6f},
    {"CesiumMan 1.2", "khronos/CesiumMan.glb", "", 1.2f},
    {"quaternius Sheep Walk 0.5", "quaternius/Sheep.glb", "Walk", 0.5f},
    {"phoenix 1.0", "sketchfab/phoenix_bird.glb", "Take 001", 1.0f},
    {"khronos Fox Walk 0.6", "khronos/Fox.glb", "Walk", 0.6f},
    {"khronos Fox Survey 3.0", "khronos/Fox.glb", "Survey", 3.0f},
    {"CesiumMan 1.8", "khronos/CesiumMan.glb", "", 1.8f},
};

// `host_split`: the renderer rasterises small triangles on the host (RendererConfig::
// host_small_triangle_centres = 16), which changes a few silhouette pixels per view: the
// matcher's results should not hinge on them.
render::Renderer& pair_renderer(bool host_split) {
  static std::unique_ptr<render::Renderer> renderers[2];
  if (!renderers[host_split]) {
    render::RendererConfig config;
    config.host_small_triangle_centres = host_split ? 16 : 0;
    renderers[host_split] = render::Renderer::create(config);
  }
  return *renderers[host_split];
}

const test::RenderPair& textured_pair(size_t index, bool host_split = false) {
  static std::map<std::pair<size_t, bool>, test::RenderPair> pairs;
  auto it = pairs.find({index, host_split});
  if (it == pairs.end()) {
    const PairSpec& spec = kPairs[index];
    asset::Asset a = std::string(spec.asset).empty()
                         ? asset::make_sample_asset()
                         : asset::load_asset_file(test::shared_path(std::string("assets/") + spec.asset));
    it = pairs.emplace(std::make_pair(index, host_split),
                       test::make_render_pair(pair_renderer(host_split), std::move(a), spec.clip, spec.time))
             .first;
  }
  return it->second;
}

template <typename Fn>
std::vector<keypoints::ViewCorrespondences> timed(benchmark::State& state, Fn fn) {
  std::vector<keypoints::ViewCorrespondences> views;
  double seconds = 0;
  for (auto _ : state) {
    const double start = wall_seconds();
    views = fn();
    seconds += wall_seconds() - start;
  }
  state.counters["ms_per_view"] = 1e3 * seconds / double(state.iterations()) / double(views.size());
  return views;
}

void report(benchmark::State& state, const test::RenderPair& p, const std::vector<keypoints::ViewCorrespondences>& views) {
  const test::InlierCount count = test::count_inliers(p, views);
  state.counters["matches_per_view"] = double(count.matches) / views.size();
  state.counters["inlier_ratio"] = count.ratio();
}

// Per view " matches:inlier ratio", for a benchmark's label.
std::string per_view_cells(const test::RenderPair& p, const std::vector<keypoints::ViewCorrespondences>& views) {
  std::string cells;
  for (const auto& v : views) {
    const test::InlierCount c = test::count_inliers(p, {v});
    char cell[48];
    std::snprintf(cell, sizeof cell, " %zu:%.2f", c.matches, c.ratio());
    cells += cell;
  }
  return cells;
}

// Per view " matches:ratio>matches:ratio", two results of the same views side by side.
std::string before_after_cells(const test::RenderPair& p, const std::vector<keypoints::ViewCorrespondences>& before,
                               const std::vector<keypoints::ViewCorrespondences>& after) {
  std::string cells;
  for (size_t v = 0; v < std::min(before.size(), after.size()); ++v) {
    const test::InlierCount b = test::count_inliers(p, {before[v]}), a = test::count_inliers(p, {after[v]});
    char cell[64];
    std::snprintf(cell, sizeof cell, " %zu:%.2f>%zu:%.2f", b.matches, b.ratio(), a.matches, a.ratio());
    cells += cell;
  }
  return cells;
}

// The per-view target: at least 50 matches and 80 % of them within 3 px.
void report_per_view(benchmark::State& state, const test::RenderPair& p,
                     const std::vector<keypoints::ViewCorrespondences>& views) {
  report(state, p, views);
  double min_matches = 1e9, min_ratio = 1, meeting = 0;
  for (const auto& v : views) {
    const double n = double(v.pairs.size()), ratio = test::count_inliers(p, {v}).ratio();
    min_matches = std::min(min_matches, n);
    min_ratio = std::min(min_ratio, ratio);
    if (n >= 50 && ratio >= 0.8) ++meeting;
  }
  state.counters["min_matches_view"] = min_matches;
  state.counters["min_inlier_ratio_view"] = min_ratio;
  state.counters["views_on_target"] = meeting;
}

const char* stage_name(int64_t stage) {
  return stage == 0 ? " unverified" : stage == 1 ? " verified" : " default (verified+flow seeds+guided)";
}

// Arguments: pair index, detector (0 SIFT, 1 AKAZE), stage (0 raw matches, 1 local verification
// of the detector's matches, 2 the default: + flow seeds in sparse views + guided matching).
void BM_ClassicalPairs(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)));
  keypoints::ClassicalOptions o;
  o.detector = state.range(1) == 0 ? keypoints::ClassicalOptions::Detector::kSift : keypoints::ClassicalOptions::Detector::kAkaze;
  o.verify_locally = state.range(2) != 0;
  o.flow_seeds = state.range(2) >= 2;
  if (state.range(2) < 2) o.guided.rounds = 0;
  const auto views = timed(state, [&] { return keypoints::match_classical(p.sources, p.targets, p.geometry, o); });
  report_per_view(state, p, views);
  state.SetLabel(std::string(kPairs[state.range(0)].label) + (state.range(1) == 0 ? " SIFT" : " AKAZE") +
                 stage_name(state.range(2)));
}
BENCHMARK(BM_ClassicalPairs)
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {0, 1}, {0, 1, 2}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

void BM_Classical(benchmark::State& state) {
  const auto& p = sample_pair();
  keypoints::ClassicalOptions o;
  o.detector = state.range(0) == 0 ? keypoints::ClassicalOptions::Detector::kSift : keypoints::ClassicalOptions::Detector::kAkaze;
  o.verify_locally = state.range(1) != 0;
  o.flow_seeds = state.range(1) >= 2;
  if (state.range(1) < 2) o.guided.rounds = 0;
  const auto views = timed(state, [&] { return keypoints::match_classical(p.sources, p.targets, p.geometry, o); });
  report(state, p, views);
  state.SetLabel(std::string(state.range(0) == 0 ? "SIFT" : "AKAZE") + stage_name(state.range(1)));
}
BENCHMARK(BM_Classical)->ArgsProduct({{0, 1}, {0, 1, 2}})->Unit(benchmark::kMillisecond)->Iterations(3);

// Tuning of the verified AKAZE matcher: pair index, Lowe ratio ×100, detector threshold ×1e5.
void BM_ClassicalTuning(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)));
  keypoints::ClassicalOptions o;
  o.detector = keypoints::ClassicalOptions::Detector::kAkaze;
  o.ratio = static_cast<float>(state.range(1)) / 100.0f;
  o.akaze_threshold = static_cast<float>(state.range(2)) * 1e-5f;
  const auto views = timed(state, [&] { return keypoints::match_classical(p.sources, p.targets, p.geometry, o); });
  report_per_view(state, p, views);
  state.SetLabel(kPairs[state.range(0)].label);
}
BENCHMARK(BM_ClassicalTuning)
    ->ArgsProduct({{2, 3, 5, 6, 8}, {80, 90}, {100, 30}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// Per view of each pair: "matches:inlier ratio" for each view in the label, to see which views
// miss the target and why. Arguments: pair index; stage (0 verified, 1 + guided matching without
// flow seeds = the previous default, 2 the default = + flow seeds in views with < 30 verified
// detector matches, 3 + flow seeds in every view); flow round-trip tolerance ×10 px and flow
// upscale (0 = default); the seeds' texture floors: contrast and corner gradient ×10 (−1 =
// default); renderer (0 default, 1 host small-triangle split).
void BM_ClassicalPerView(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)), state.range(6) != 0);
  keypoints::ClassicalOptions o;
  const int64_t stage = state.range(1);
  if (stage == 0) o.guided.rounds = 0;
  o.flow_seeds = stage >= 2;
  if (stage == 3) o.flow_below_verified = 0;
  if (state.range(2) > 0) o.flow.max_round_trip_px = static_cast<float>(state.range(2)) / 10.0f;
  if (state.range(3) > 0) o.flow.upscale = static_cast<float>(state.range(3));
  if (state.range(4) >= 0) o.flow.min_patch_contrast = static_cast<float>(state.range(4));
  if (state.range(5) >= 0) o.flow.min_corner_gradient = static_cast<float>(state.range(5)) / 10.0f;
  const auto views = timed(state, [&] { return keypoints::match_classical(p.sources, p.targets, p.geometry, o); });
  report_per_view(state, p, views);
  static const char* const kStages[] = {" verified", " verified+guided", " + flow seeds (sparse views)",
                                        " + flow seeds (every view)"};
  const std::string label = std::string(kPairs[state.range(0)].label) + kStages[stage] +
                      (state.range(6) ? " host-split render" : "") + ":";
  state.SetLabel(label + per_view_cells(p, views));
}
BENCHMARK(BM_ClassicalPerView)
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {0, 1, 2, 3}, {0}, {0}, {-1}, {-1}, {0, 1}})
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {2, 3}, {5, 20}, {1, 2}, {-1, 0}, {-1, 10}, {0}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// Texture-twin resolution (texture_twins.h), the matcher's last step: per view "matches:inlier
// ratio" without > with it, how many matches moved to a twin, and the pass's own time (index
// build + resolution of all views; the matching itself is not timed). Argument: pair index.
void BM_TextureTwins(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)));
  keypoints::ClassicalOptions off;
  off.twins.enabled = false;
  const auto before = keypoints::match_classical(p.sources, p.targets, p.geometry, off);
  std::vector<keypoints::ViewCorrespondences> after;
  size_t moved = 0, twinned = 0;
  for (auto _ : state) {
    after = before;
    moved = 0;
    const keypoints::TextureTwins twins(p.geometry);
    for (auto& v : after)
      moved += keypoints::resolve_texture_twins(v.pairs, p.sources[v.view].camera, p.geometry, twins);
    state.PauseTiming();
    twinned = 0;
    for (const auto& v : before)
      for (const auto& c : v.pairs) twinned += !twins.twins_of(c.surface).points.empty();
    state.ResumeTiming();
  }
  size_t matches = 0;
  for (const auto& v : before) matches += v.pairs.size();
  report_per_view(state, p, after);
  state.counters["moved"] = double(moved);
  state.counters["with_twin_fraction"] = matches ? double(twinned) / double(matches) : 0.0;
  state.SetLabel(std::string(kPairs[state.range(0)].label) + ":" + before_after_cells(p, before, after));
}
BENCHMARK(BM_TextureTwins)
    ->DenseRange(0, std::size(kPairs) - 1, 1)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3);

// The flow seeds alone, before any verification: per view "seeds:inlier ratio". Arguments: pair
// index, round-trip tolerance ×10 px, upscale, grid step px, texture floors (contrast, corner
// gradient ×10; −1 = defaults, which are off).
void BM_FlowSeeds(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)));
  keypoints::FlowSeedOptions o;
  o.max_round_trip_px = static_cast<float>(state.range(1)) / 10.0f;
  o.upscale = static_cast<float>(state.range(2));
  o.grid_step_px = static_cast<float>(state.range(3));
  if (state.range(4) >= 0) o.min_patch_contrast = static_cast<float>(state.range(4));
  if (state.range(5) >= 0) o.min_corner_gradient = static_cast<float>(state.range(5)) / 10.0f;
  const auto views = timed(state, [&] {
    std::vector<keypoints::ViewCorrespondences> out;
    for (size_t v = 0; v < p.sources.size(); ++v)
      out.push_back({static_cast<int>(v), keypoints::flow_seeds(p.sources[v], p.targets[v].image, p.targets[v].mask,
                                                                p.geometry, o)});
    return out;
  });
  report(state, p, views);
  const std::string label = std::string(kPairs[state.range(0)].label) + ":";
  state.SetLabel(label + per_view_cells(p, views));
}
BENCHMARK(BM_FlowSeeds)
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {5, 10, 20}, {1, 2}, {4}, {-1, 6}, {-1, 10}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// Tuning of guided matching on the verified AKAZE matches: pair index, colour (0 grey, 1 RGB),
// min NCC ×100, patch radius (px); two rounds.
void BM_GuidedTuning(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)));
  keypoints::ClassicalOptions o;
  o.guided.colour = state.range(1) != 0;
  o.guided.min_ncc = static_cast<float>(state.range(2)) / 100.0f;
  o.guided.patch_radius_px = static_cast<int>(state.range(3));
  const auto views = timed(state, [&] { return keypoints::match_classical(p.sources, p.targets, p.geometry, o); });
  report_per_view(state, p, views);
  state.SetLabel(kPairs[state.range(0)].label);
}
BENCHMARK(BM_GuidedTuning)
    ->ArgsProduct({{3, 4, 5, 6, 8, 9}, {0, 1}, {85, 90}, {5, 7}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// Pose-guided re-matching, wired as the pipeline wires it (pipeline/tail.h): the default
// matcher, the annealed robust solve, the solved pose's prediction of every source pixel, the
// re-matching of every view against it, and the second solve. Label: per view
// "matches:inlier ratio" before → after. Counters: views on target before and after, the radius,
// CPU ms per view of the extra stage (prediction + re-matching; not the second solve), the pose
// error (MPJPE % of the diagonal) of the first and second solve, and how far the prediction is
// from the truth (median over the source pixels of a 4-px grid that are visible in both).
// Arguments: pair index; radius in noise scales ×10 (0 = default); minimum radius ×10 px (0 =
// default); texture floors (contrast, corner gradient ×10; −1 = default); second solve (0 default,
// 1 the first solve's whole annealed schedule, 2 to 5 diagnostics: see below).
void BM_PoseGuided(benchmark::State& state) {
  const auto& p = textured_pair(static_cast<size_t>(state.range(0)));
  pipeline::ArticulateOptions options;
  if (state.range(1) > 0) options.rematch.radius_noise_scales = static_cast<double>(state.range(1)) / 10.0;
  if (state.range(2) > 0) options.rematch.min_radius_px = static_cast<double>(state.range(2)) / 10.0;
  if (state.range(3) >= 0) options.rematch.matching.min_patch_contrast = static_cast<float>(state.range(3));
  if (state.range(4) >= 0) options.rematch.matching.min_corner_gradient = static_cast<float>(state.range(4)) / 10.0f;
  // The second solve: 0 the default, 1 the whole annealed schedule again from the first pose.
  if (state.range(5) == 1) options.rematch.resolve_loss_scales_px = options.loss_scales_px;
  // 4: only the rejection half of re-matching, 5: only the search for new matches.
  if (state.range(5) == 4) options.rematch.matching.add = false;
  if (state.range(5) == 5) options.rematch.matching.reject = false;
  const keypoints::ClassicalOptions classical = options.keypoints.classical;
  const auto before = keypoints::match_classical(p.sources, p.targets, p.geometry, classical);
  std::vector<keypoints::ViewCorrespondences> after;
  solve::SolveResult first, second, same_again;
  double radius = 0, extra_cpu_s = 0, wall_s = 0;
  std::vector<keypoints::DensePrediction> predictions;
  for (auto _ : state) {
    first = pipeline::solve_correspondences(p.asset, p.framing, p.cameras, before, options.loss_scales_px,
                                            options.solve);
    const double cpu0 = process_cpu_seconds(), wall0 = wall_seconds();
    radius = pipeline::rematch_radius_px(first, options.rematch);
    predictions = pipeline::predict_source_pixels(pair_renderer(false), p.asset, p.framing, p.cameras, p.sources, first,
                                                  options.render, options.rematch.visibility_tolerance_px);
    after = pipeline::rematch_views(p.sources, p.targets, p.geometry, before, predictions, radius, options.rematch,
                                    classical);
    extra_cpu_s += process_cpu_seconds() - cpu0;
    wall_s += wall_seconds() - wall0;
    // Diagnostics of the second solve: 2 every re-matched pair at confidence 1, 3 the second
    // solve's priors not adapted to the (smaller) noise of the re-matched set.
    auto resolve_set = after;
    if (state.range(5) == 2)
      for (auto& v : resolve_set)
        for (auto& c : v.pairs) c.confidence = 1.0f;
    solve::SolveOptions second_options = options.solve;
    if (state.range(5) == 3) second_options.adapt_prior_to_noise = false;
    second = pipeline::solve_correspondences(p.asset, p.framing, p.cameras, resolve_set,
                                             options.rematch.resolve_loss_scales_px, second_options, &first.pose);
  }
  // The second solve on the matches as they were: what the extra round does without re-matching.
  same_again = pipeline::solve_correspondences(p.asset, p.framing, p.cameras, before,
                                               options.rematch.resolve_loss_scales_px, options.solve, &first.pose);
  const double views = double(p.sources.size()), iterations = double(state.iterations());
  auto on_target = [&](const std::vector<keypoints::ViewCorrespondences>& set) {
    int n = 0;
    for (const auto& v : set) {
      const test::InlierCount c = test::count_inliers(p, {v});
      n += c.matches >= 50 && c.ratio() >= 0.8;
    }
    return n;
  };
  // The prediction's own error against the truth (never used by the stage itself).
  std::vector<double> prediction_error;
  for (size_t v = 0; v < p.sources.size(); ++v)
    for (int y = 2; y < p.sources[v].triangle_ids.rows; y += 4)
      for (int x = 2; x < p.sources[v].triangle_ids.cols; x += 4) {
        if (!predictions[v].visible.at<uint8_t>(y, x)) continue;
        const int t = p.sources[v].triangle_ids.at<int32_t>(y, x);
        const cv::Vec2f b = p.sources[v].barycentrics.at<cv::Vec2f>(y, x);
        const auto truth = test::true_target_position(p, static_cast<int>(v), {static_cast<uint32_t>(t), b[0], b[1]});
        if (!truth) continue;
        const cv::Vec2f q = predictions[v].target_px.at<cv::Vec2f>(y, x);
        prediction_error.push_back((*truth - Eigen::Vector2f(q[0], q[1])).norm());
      }
  std::sort(prediction_error.begin(), prediction_error.end());
  const auto quantile = [&](double q) {
    return prediction_error.empty() ? -1.0 : prediction_error[size_t(q * double(prediction_error.size() - 1))];
  };
  state.counters["views_on_target_before"] = on_target(before);
  state.counters["views_on_target_after"] = on_target(after);
  state.counters["radius_px"] = radius;
  state.counters["extra_cpu_ms_per_view"] = 1e3 * extra_cpu_s / iterations / views;
  state.counters["extra_wall_ms_per_view"] = 1e3 * wall_s / iterations / views;
  state.counters["second_solve_ms"] = 1e3 * second.time_s;
  state.counters["mpjpe_first"] = pipeline::pose_error(p.asset, first.pose, p.target_pose).mpjpe_percent;
  state.counters["mpjpe_second"] = pipeline::pose_error(p.asset, second.pose, p.target_pose).mpjpe_percent;
  state.counters["mpjpe_resolve_unmatched"] = pipeline::pose_error(p.asset, same_again.pose, p.target_pose).mpjpe_percent;
  state.counters["prediction_err_median_px"] = quantile(0.5);
  state.counters["prediction_err_p90_px"] = quantile(0.9);
  state.SetLabel(std::string(kPairs[state.range(0)].label) + ":" + before_after_cells(p, before, after));
}
BENCHMARK(BM_PoseGuided)
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {0}, {0}, {-1}, {-1}, {0, 1, 2, 3, 4, 5}})
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {20, 40}, {0}, {-1}, {-1}, {0}})
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {0}, {60, 100, 150}, {-1, 0}, {-1, 0}, {0}})
    ->ArgsProduct({benchmark::CreateDenseRange(0, std::size(kPairs) - 1, 1), {0}, {0}, {0}, {0}, {0}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

void BM_SuperAnimalContractFixture(benchmark::State& state) {
  const char* dir = std::getenv("A3D_KEYPOINTS_FIXTURE_DIR");
  if (!dir) {
    state.SkipWithError("set A3D_KEYPOINTS_FIXTURE_DIR to the output of tools/make_superanimal_fixture.py");
    return;
  }
  diffusion::apply_torch_threads({});  // all cores, as the server runs a job
  const auto& p = sample_pair();
  const auto detector = keypoints::SuperAnimalDetector::load(std::string(dir) + "/superanimal_quadruped.pt");
  keypoints::SuperAnimalPairingOptions o;
  o.min_score = 0.0f;  // random weights: scores carry no meaning
  const auto views = timed(state, [&] { return keypoints::match_superanimal(*detector, p.sources, p.targets, p.geometry, o); });
  report(state, p, views);
}
BENCHMARK(BM_SuperAnimalContractFixture)->Unit(benchmark::kMillisecond)->Iterations(3);

void BM_DiffusionFeaturesTiny(benchmark::State& state) {
  diffusion::apply_torch_threads({});  // all cores, as the server runs a job
  const auto& p = sample_pair();
  const auto cfg = diffusion::named_model_config("tiny");
  diffusion::Weights w = diffusion::Weights::random(1);
  diffusion::MultiViewUNet unet(cfg.unet, w);
  diffusion::AutoencoderKL vae(cfg.vae, w);
  keypoints::DiffusionFeatureOptions o;
  o.input_size = static_cast<int>(state.range(0));
  o.output_blocks = {std::min(5, unet.num_output_blocks() - 1)};
  const keypoints::DiffusionFeatureExtractor ex(unet, vae, cfg.schedule, at::zeros({1, 77, cfg.unet.context_dim}), o);
  const auto views = timed(state, [&] { return keypoints::match_features_with(ex, p.sources, p.targets, p.geometry); });
  report(state, p, views);
}
BENCHMARK(BM_DiffusionFeaturesTiny)->Arg(256)->Unit(benchmark::kMillisecond)->Iterations(2);

// The feature path as the text pipeline serves it: pipeline::resident_feature_extractor (DIFT's
// output_blocks[5] tap, the model's image size, grid = size / 4) over a model directory, e.g. the
// full-size one `articulate3d-tool init-weights --config full` writes (random weights: the time is
// real, the matches mean nothing). One call = the 8 source renders and the 8 targets, each set one
// multi-view UNet pass. Arg: 0 f32, 1 bf16. Counters beside the per-view wall time: process CPU
// seconds per call (libtorch's threads included), the model's load time, the thread count and the
// peak RSS.
void BM_DiffusionFeaturesModel(benchmark::State& state) {
  const char* dir = std::getenv("A3D_FEATURES_MODEL_DIR");
  if (!dir) {
    state.SkipWithError("set A3D_FEATURES_MODEL_DIR to a model directory (articulate3d-tool init-weights)");
    return;
  }
  const int threads = diffusion::apply_torch_threads({});  // all cores, as the server runs a job
  const auto& p = sample_pair();
  diffusion::ModelParts parts;
  parts.vae_decoder = false;  // the feature pass encodes only
  parts.precision = state.range(0) ? diffusion::Precision::kBF16 : diffusion::Precision::kF32;
  const double load_start = wall_seconds();
  const auto model = diffusion::MvDreamModel::load(dir, parts);
  const double load_s = wall_seconds() - load_start;
  const auto extractor = pipeline::resident_feature_extractor(model);
  const double cpu0 = process_cpu_seconds();
  const auto views = timed(state, [&] { return keypoints::match_features_with(*extractor, p.sources, p.targets, p.geometry); });
  state.counters["cpu_s_per_call"] = (process_cpu_seconds() - cpu0) / double(state.iterations());
  state.counters["load_s"] = load_s;
  state.counters["torch_threads"] = threads;
  state.counters["peak_rss_gb"] = peak_rss_gb();
  report(state, p, views);
  state.SetLabel(extractor->describe());
}
BENCHMARK(BM_DiffusionFeaturesModel)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
