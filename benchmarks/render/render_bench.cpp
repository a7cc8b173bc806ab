// 8 views of a skinned mesh at 256² and 512², ~10k / 100k / 1M triangles, all buffers read back,
// against the single-threaded CPU reference rasteriser (CPU skinning + 8 views) in the same run.
//   bench_render [--benchmark_filter=...]     (A3D_SHARED_DIR overrides ../shared)
#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdlib>
#include <map>
#include <memory>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "reference_raster.h"
#include "render/renderer.h"
#include "test_meshes.h"

namespace {

using namespace a3d;

std::string shared(const std::string& rel) {
  const char* env = std::getenv("A3D_SHARED_DIR");
  return std::string(env && *env ? env : A3D_SHARED_DIR_DEFAULT) + "/" + rel;
}

struct Scene {
  asset::Asset asset;
  asset::Pose pose;
  render::Framing framing;
};

// size class → (shared asset, subdivision levels): each at least the nominal triangle count.
const Scene& scene(int size_class) {
  static std::map<int, std::unique_ptr<Scene>> scenes;
  auto& s = scenes[size_class];
  if (!s) {
    static const std::pair<const char*, int> recipes[] = {
        {"assets/quaternius/Sheep.glb", 1}, {"assets/quaternius/Alpaca.glb", 3}, {"assets/khronos/CesiumMan.glb", 4}};
    s = std::make_unique<Scene>();
    s->asset = asset::load_asset_file(shared(recipes[size_class].first));
    s->framing = render::rest_framing(s->asset);
    for (int i = 0; i < recipes[size_class].second; ++i) s->asset = test::subdivide(s->asset);
    const auto& clip = s->asset.clips.front();
    s->pose = asset::sample_clip(s->asset, clip, clip.start + 0.5f * clip.duration());
  }
  return *s;
}

render::Renderer& renderer() {
  static std::unique_ptr<render::Renderer> r = render::Renderer::create({});
  return *r;
}

double cpu_reference_ms(const Scene& s, const std::vector<render::Camera>& cams) {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<Eigen::Vector3f> world = asset::posed_vertices(s.asset, s.pose);
  for (auto& p : world) p = s.framing.apply(p);
  for (const auto& c : cams) benchmark::DoNotOptimize(test::reference_rasterize(world, s.asset.mesh.indices, c));
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// The renderer's stage times summed over the timed loop, reported as means per 8-view set.
struct StageSums {
  render::RenderStats sum;
  void add(const render::RenderStats& st) {
    sum.prepare_ms += st.prepare_ms;
    sum.skin_ms += st.skin_ms;
    sum.cull_ms += st.cull_ms;
    sum.drawn_triangles += st.drawn_triangles;
    sum.raster_ms += st.raster_ms;
    sum.transfer_ms += st.transfer_ms;
    sum.resolve_ms += st.resolve_ms;
  }
  void report(benchmark::State& state) const {
    const double it = static_cast<double>(state.iterations());
    state.counters["prep_ms"] = sum.prepare_ms / it;
    state.counters["skin_ms"] = sum.skin_ms / it;
    state.counters["cull_ms"] = sum.cull_ms / it;
    state.counters["drawn_per_view"] = static_cast<double>(sum.drawn_triangles) / it / 8;
    state.counters["raster_ms"] = sum.raster_ms / it;
    state.counters["idcopy_ms"] = sum.transfer_ms / it;
    state.counters["resolve_ms"] = sum.resolve_ms / it;
  }
};

void BM_Vulkan8Views(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  const int size = static_cast<int>(state.range(1));
  const auto cams = render::reference_views(8, size);
  renderer().render(s.asset, s.pose, s.framing, cams);  // upload + warm-up
  renderer().render(s.asset, s.pose, s.framing, cams);
  StageSums sums;
  for (auto _ : state) {
    benchmark::DoNotOptimize(renderer().render(s.asset, s.pose, s.framing, cams));
    sums.add(renderer().last_stats());
  }
  sums.report(state);
  const double tris = static_cast<double>(s.asset.mesh.triangle_count());
  state.counters["triangles"] = tris;
  state.counters["tri_per_s"] = benchmark::Counter(tris * 8, benchmark::Counter::kIsIterationInvariantRate);
  // The CPU reference of the same scene, best of 3, measured in this run.
  double cpu = 1e30;
  for (int i = 0; i < 3; ++i) cpu = std::min(cpu, cpu_reference_ms(s, cams));
  state.counters["cpu_ref_ms"] = cpu;
}
BENCHMARK(BM_Vulkan8Views)->ArgsProduct({{0, 1, 2}, {256, 512}})->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

// The small-triangle threshold (RendererConfig::host_small_triangle_centres) side by side in one
// run: 0 = the device draws every triangle that survives the cull (the design before session 4);
// the default on lavapipe is 16.
void BM_SmallTriangleThreshold(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  const auto cams = render::reference_views(8, static_cast<int>(state.range(1)));
  static std::map<int, std::unique_ptr<render::Renderer>> renderers;
  auto& r = renderers[static_cast<int>(state.range(2))];
  if (!r) {
    render::RendererConfig config;
    config.host_small_triangle_centres = static_cast<int>(state.range(2));
    r = render::Renderer::create(config);
  }
  r->render(s.asset, s.pose, s.framing, cams);
  StageSums sums;
  for (auto _ : state) {
    benchmark::DoNotOptimize(r->render(s.asset, s.pose, s.framing, cams));
    sums.add(r->last_stats());
  }
  sums.report(state);
}
BENCHMARK(BM_SmallTriangleThreshold)
    ->ArgsProduct({{1, 2}, {512}, {0, 1, 2, 4, 9, 16, 64}})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

void BM_CpuReference8Views(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  const auto cams = render::reference_views(8, static_cast<int>(state.range(1)));
  for (auto _ : state) benchmark::DoNotOptimize(cpu_reference_ms(s, cams));
  state.counters["triangles"] = static_cast<double>(s.asset.mesh.triangle_count());
}
BENCHMARK(BM_CpuReference8Views)->ArgsProduct({{0, 1, 2}, {256, 512}})->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

// Instance + device + pipelines, then the first 8 × 512² render of the 10k mesh (upload and
// first-frame shader variants included), on a fresh renderer each time.
void BM_FirstCall(benchmark::State& state) {
  const Scene& s = scene(0);
  const auto cams = render::reference_views(8, 512);
  double create_ms = 0, first_ms = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    auto r = render::Renderer::create({});
    const auto t1 = std::chrono::steady_clock::now();
    benchmark::DoNotOptimize(r->render(s.asset, s.pose, s.framing, cams));
    const auto t2 = std::chrono::steady_clock::now();
    create_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    first_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
  }
  state.counters["create_ms"] = create_ms;
  state.counters["first_render_ms"] = first_ms;
}
BENCHMARK(BM_FirstCall)->Iterations(3)->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

}  // namespace

BENCHMARK_MAIN();
