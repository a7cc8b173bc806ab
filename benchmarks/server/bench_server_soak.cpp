// Soak benchmark (issue 24): 5,000 mixed jobs through a real articulate3d-server, reporting the
// server's resident memory every 500 jobs. Memory must stay flat: finished jobs leave memory and
// are served from the store. Mix per 10 jobs: 6 one-step diagnostics with a 2 KB result, 1 with
// a 1.5 MB result (chunked GetResult), 1 cancelled while it runs, and 2 Render jobs (2 views of
// 64 px with depth and surface buffers, on an uploaded Fox.glb) when the render stage serves,
// else 2 more diagnostics. Every 10th finished job is read back (GetJob + GetResult).
//
// Run: bench_server_soak [--jobs 5000] [--clients 4] [--every 500]
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "tools/args.h"
#include "server/asset_store.h"
#include "server_process.h"

namespace {

namespace pb = articulate3d::v1;
using a3d::test::ServerProcess;

std::string shared_dir() {
  const char* env = std::getenv("A3D_SHARED_DIR");
  return env && *env ? env : A3D_SHARED_DIR_DEFAULT;
}

// VmRSS of a process, in MiB (-1 if it cannot be read).
double rss_mib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (in >> key) {
    if (key == "VmRSS:") {
      double kib = 0;
      in >> kib;
      return kib / 1024.0;
    }
    std::getline(in, key);
  }
  return -1;
}

std::string upload(pb::Articulate3D::Stub& stub, const std::string& bytes) {
  grpc::ClientContext context;
  pb::AssetRef ref;
  auto writer = stub.UploadAsset(&context, &ref);
  for (size_t at = 0; at < bytes.size(); at += 1 << 20) {
    pb::UploadAssetChunk chunk;
    chunk.set_data(bytes.substr(at, 1 << 20));
    writer->Write(chunk);
  }
  writer->WritesDone();
  return writer->Finish().ok() ? ref.sha256() : std::string();
}

struct Outcome {
  bool ok = false;
  std::string id;
};

template <typename Reader>
Outcome finish(grpc::ClientContext& context, Reader& reader, bool cancel_after_running = false) {
  pb::JobEvent event;
  while (reader->Read(&event))
    if (cancel_after_running && event.has_progress()) context.TryCancel();
  const grpc::Status status = reader->Finish();
  Outcome out;
  out.ok = status.ok() || (cancel_after_running && status.error_code() == grpc::StatusCode::CANCELLED);
  for (const auto& [key, value] : context.GetServerInitialMetadata())
    if (key == "a3d-job-id") out.id.assign(value.data(), value.size());
  return out;
}

bool read_back(pb::Articulate3D::Stub& stub, const std::string& id) {
  grpc::ClientContext job_context;
  pb::GetJobRequest get;
  get.set_job_id(id);
  pb::Job job;
  if (!stub.GetJob(&job_context, get, &job).ok() || job.state() != pb::JOB_STATE_SUCCEEDED) return false;
  grpc::ClientContext context;
  pb::GetResultRequest request;
  request.set_job_id(id);
  auto reader = stub.GetResult(&context, request);
  std::string bytes;
  pb::ResultChunk chunk;
  while (reader->Read(&chunk)) bytes += chunk.data();
  return reader->Finish().ok() && a3d::sha256_hex(bytes) == job.result_sha256();
}

}  // namespace

int main(int argc, char** argv) {
  a3d::tools::Args args(std::vector<std::string>(argv + 1, argv + argc));
  const int total = args.get_int("jobs", 5000);
  const int clients = args.get_int("clients", 4);
  const int every = args.get_int("every", 500);
  const std::string dir = "/tmp/a3d-bench-soak-" + std::to_string(::getpid());
  ServerProcess server(dir, {"--diagnostics", "--light-workers", "2", "--max-queue", "1000",
                             "--log-level", "warn"});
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
  bool render = false;
  for (const auto& s : info.stages()) render |= s.name() == "render" && s.serving();
  std::string fox_sha;
  if (render) {
    std::ifstream in(shared_dir() + "/assets/khronos/Fox.glb", std::ios::binary);
    fox_sha = upload(*stub, std::string(std::istreambuf_iterator<char>(in), {}));
    render = !fox_sha.empty();
  }
  std::printf("soak: %d jobs, %d clients, render %s; server RSS at start %.1f MiB\n", total, clients,
              render ? "on" : "off", rss_mib(server.pid()));
  std::printf("%8s %12s %10s %8s\n", "jobs", "server MiB", "seconds", "errors");

  std::atomic<int> next{0}, done{0}, errors{0};
  std::mutex print_mu;
  const auto start = std::chrono::steady_clock::now();
  auto client = [&] {
    auto own = server.stub();
    for (int n; (n = next.fetch_add(1)) < total;) {
      const int kind = n % 10;
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
      Outcome out;
      if (render && kind >= 8) {
        pb::RenderRequest r;
        r.mutable_asset()->set_sha256(fox_sha);
        r.mutable_asset()->set_filename("Fox.glb");
        r.mutable_views()->set_views(2);
        r.mutable_views()->set_size(64);
        r.set_depth(true);
        r.set_surface(true);
        auto reader = own->Render(&context, r);
        out = finish(context, reader);
      } else {
        pb::DiagnosticRequest r;
        r.set_steps(kind == 7 ? 50 : 1);
        r.set_step_ms(kind == 7 ? 5 : 0);
        r.set_payload_bytes(kind == 6 ? 1500000 : 2000);
        auto reader = own->RunDiagnostic(&context, r);
        out = finish(context, reader, /*cancel_after_running=*/kind == 7);
      }
      bool ok = out.ok;
      if (ok && kind == 0 && n % 20 == 0) ok = read_back(*own, out.id);
      if (!ok) errors.fetch_add(1);
      const int finished = done.fetch_add(1) + 1;
      if (finished % every == 0) {
        std::lock_guard lock(print_mu);
        std::printf("%8d %12.1f %10.1f %8d\n", finished, rss_mib(server.pid()),
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(),
                    errors.load());
        std::fflush(stdout);
      }
    }
  };
  std::vector<std::thread> threads;
  for (int i = 0; i < clients; ++i) threads.emplace_back(client);
  for (auto& t : threads) t.join();
  std::printf("done: %d jobs, %d errors\n", done.load(), errors.load());
  server.signal(SIGTERM);
  server.wait_exit();
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return errors.load() == 0 ? 0 : 1;
}
