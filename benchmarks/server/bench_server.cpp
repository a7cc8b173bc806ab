// Server benchmarks against a real articulate3d-server on 127.0.0.1:
//   1. unary RPC round trip (GetServerInfo),
//   2. a minimal job round trip (1-step diagnostic: queue + store + stream),
//   3. streaming event latency (server timestamp → client receipt, same clock),
//   4. Render over RPC vs the direct library call (when the render stage is built in),
//   5. bounded load tests: N concurrent clients for S seconds on Render (else a diagnostic job)
//      and on SolvePose, reporting throughput, p50/p99 and errors.
#include <algorithm>
#include <csignal>
#include <unistd.h>
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <thread>

#include "tools/args.h"
#include "server_process.h"
#include "surface_matches.h"

#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "render/renderer.h"

namespace {

using a3d::test::ServerProcess;
namespace pb = articulate3d::v1;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

struct Stats {
  std::vector<double> ms;
  double percentile(double p) {
    if (ms.empty()) return 0;
    std::sort(ms.begin(), ms.end());
    return ms[std::min(ms.size() - 1, static_cast<size_t>(p * (ms.size() - 1) + 0.5))];
  }
  void print(const char* name) {
    std::printf("%-40s n=%-6zu p50 %8.3f ms  p99 %8.3f ms\n", name, ms.size(), percentile(0.5),
                percentile(0.99));
  }
};

std::string shared_dir() {
  const char* env = std::getenv("A3D_SHARED_DIR");
  return env && *env ? env : A3D_SHARED_DIR_DEFAULT;
}

pb::RenderRequest render_request(const std::string& bytes, int views, int size) {
  pb::RenderRequest r;
  r.mutable_asset()->set_data(bytes);
  r.mutable_asset()->set_filename("Fox.glb");
  r.mutable_views()->set_views(views);
  r.mutable_views()->set_size(size);
  return r;
}

bool run_job(pb::Articulate3D::Stub& stub, const pb::RenderRequest* render,
             const pb::DiagnosticRequest* diagnostic, Stats* event_latency = nullptr) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto reader = render ? stub.Render(&context, *render) : stub.RunDiagnostic(&context, *diagnostic);
  pb::JobEvent event;
  while (reader->Read(&event)) {
    if (event_latency && event.has_progress()) {
      const int64_t now = std::chrono::duration_cast<std::chrono::microseconds>(
                              std::chrono::system_clock::now().time_since_epoch()).count();
      event_latency->ms.push_back((now - event.unix_ms() * 1000) / 1000.0);
    }
  }
  return reader->Finish().ok();
}

}  // namespace

int main(int argc, char** argv) {
  a3d::tools::Args args(std::vector<std::string>(argv + 1, argv + argc));
  const int clients = args.get_int("clients", 32);
  const double seconds = args.get_double("seconds", 10);
  const std::string dir = "/tmp/a3d-bench-server-" + std::to_string(::getpid());
  ServerProcess server(dir, {"--diagnostics", "--light-workers", args.get("light-workers", "2"),
                             "--max-queue", "1000", "--log-level", "warn"});
  if (!server.start()) {
    std::fprintf(stderr, "server did not start:\n%s\n", server.log().c_str());
    return 1;
  }
  auto stub = server.stub();
  pb::ServerInfo info;
  {
    grpc::ClientContext c;
    stub->GetServerInfo(&c, {}, &info);
  }
  bool render_serving = false;
  for (const auto& s : info.stages()) render_serving |= s.name() == "render" && s.serving();
  std::printf("server: %d light workers, render %s, %u hardware threads\n", info.light_workers(),
              render_serving ? "serving" : "not serving", std::thread::hardware_concurrency());

  Stats unary;
  for (int i = 0; i < 2000; ++i) {
    const auto t = Clock::now();
    grpc::ClientContext c;
    pb::ServerInfo out;
    stub->GetServerInfo(&c, {}, &out);
    unary.ms.push_back(ms_since(t));
  }
  unary.print("GetServerInfo (unary round trip)");

  Stats job;
  pb::DiagnosticRequest minimal;
  minimal.set_steps(1);
  for (int i = 0; i < 300; ++i) {
    const auto t = Clock::now();
    run_job(*stub, nullptr, &minimal);
    job.ms.push_back(ms_since(t));
  }
  job.print("1-step diagnostic job (submit→result)");

  Stats events;
  pb::DiagnosticRequest stepped;
  stepped.set_steps(200);
  stepped.set_step_ms(5);
  run_job(*stub, nullptr, &stepped, &events);
  events.print("progress event latency (server→client)");

  std::string fox;
  {
    std::ifstream in(shared_dir() + "/assets/khronos/Fox.glb", std::ios::binary);
    fox.assign(std::istreambuf_iterator<char>(in), {});
  }
  if (render_serving && !fox.empty()) {
    // RPC and direct call alternate in one loop, so that machine load shifts both alike.
    auto renderer = a3d::render::Renderer::create();
    for (const auto [views, size] : {std::pair{1, 64}, std::pair{8, 128}}) {
      const pb::RenderRequest request = render_request(fox, views, size);
      Stats rpc, direct;
      for (int i = 0; i < 60; ++i) {
        auto t = Clock::now();
        run_job(*stub, &request, nullptr);
        rpc.ms.push_back(ms_since(t));
        t = Clock::now();
        // The same work the stage does per request: load, frame, render the views (colour).
        const auto asset = a3d::asset::load_asset_bytes(
            {reinterpret_cast<const uint8_t*>(fox.data()), fox.size()}, "Fox.glb");
        const auto pose = a3d::asset::rest_pose(asset.tree);
        const auto framing = a3d::render::rest_framing(asset);
        const auto cameras = a3d::render::reference_views(views, size);
        a3d::render::RenderOptions options;
        options.buffers = a3d::render::kColor;
        renderer->render(asset, pose, framing, cameras, options);
        direct.ms.push_back(ms_since(t));
      }
      const std::string label = std::to_string(views) + " view(s) " + std::to_string(size) + " px";
      rpc.print(("Render " + label + " over RPC (job)").c_str());
      direct.print("same, direct library call");
      std::printf("RPC overhead (%s): %.3f ms at p50\n", label.c_str(),
                  rpc.percentile(0.5) - direct.percentile(0.5));
    }
  }

  // Load tests: N clients, a channel each, submitting jobs back to back for S seconds.
  std::atomic<int> errors{0};
  const auto load = [&](const char* what, const std::function<bool(pb::Articulate3D::Stub&)>& job) {
    const int before = errors.load();
    std::vector<Stats> per_client(static_cast<size_t>(clients));
    const auto until = Clock::now() + std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000));
    std::vector<std::thread> threads;
    for (int c = 0; c < clients; ++c)
      threads.emplace_back([&, c] {
        auto own = server.stub();  // a channel per client, as separate processes would have
        while (Clock::now() < until) {
          const auto t = Clock::now();
          if (!job(*own)) ++errors;
          per_client[static_cast<size_t>(c)].ms.push_back(ms_since(t));
        }
      });
    for (auto& t : threads) t.join();
    Stats all;
    for (auto& st : per_client) all.ms.insert(all.ms.end(), st.ms.begin(), st.ms.end());
    std::printf("load: %d clients x %.0f s of %s: %zu jobs, %.1f jobs/s, %d errors\n", clients,
                seconds, what, all.ms.size(), all.ms.size() / seconds, errors.load() - before);
    all.print("load test job latency");
  };
  const bool use_render = render_serving && !fox.empty();
  if (use_render) {
    const pb::RenderRequest load_render = render_request(fox, 2, 64);
    load("Render(2 views, 64 px)", [&](pb::Articulate3D::Stub& s) { return run_job(s, &load_render, nullptr); });
  } else {
    pb::DiagnosticRequest load_diag;
    load_diag.set_steps(5);
    load_diag.set_step_ms(2);
    load("diagnostic(5 x 2 ms)", [&](pb::Articulate3D::Stub& s) { return run_job(s, nullptr, &load_diag); });
  }
  bool solve_serving = false;
  for (const auto& st : info.stages()) solve_serving |= st.name() == "solve" && st.serving();
  if (use_render && solve_serving) {
    // Correspondences from a rest render's surface buffers (every 7th foreground pixel).
    pb::RenderRequest surface = render_request(fox, 2, 64);
    surface.set_surface(true);
    pb::SolvePoseRequest solve;
    *solve.mutable_asset() = surface.asset();
    *solve.mutable_views() = surface.views();
    solve.set_max_iterations(10);
    grpc::ClientContext context;
    auto reader = stub->Render(&context, surface);
    pb::JobEvent event;
    while (reader->Read(&event)) {
      if (event.has_view()) a3d::test::add_surface_matches(event.view(), 7, solve.add_correspondences());
    }
    reader->Finish();
    load("SolvePose(2 views, 10 iterations)", [&](pb::Articulate3D::Stub& s) {
      grpc::ClientContext c;
      c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
      auto r = s.SolvePose(&c, solve);
      pb::JobEvent e;
      while (r->Read(&e)) {}
      return r->Finish().ok();
    });
  }
  server.signal(SIGTERM);
  server.wait_exit();
  std::system(("rm -rf " + dir).c_str());
  return errors.load() == 0 ? 0 : 1;
}
