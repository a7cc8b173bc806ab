// The deployment mode against one PostgreSQL job store (a throw-away cluster), all on this machine:
//   1. Render and SolvePose jobs/s and p50/p99 through one replica on SQLite, one on PostgreSQL
//      and three on PostgreSQL (clients spread round-robin over the replicas), in one run;
//   2. cross-replica event latency: a progress event written by the replica running the job →
//      delivered by another replica's WatchJob (LISTEN/NOTIFY + read by sequence number);
//   3. time from a replica's kill -9 to its running job being requeued by the survivor.
// Run: bench_replicas [--clients 16] [--seconds 10] [--trials 3]; results in replicas_REPORT.md.
#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <thread>
#include <unistd.h>

#include "tools/args.h"
#include "pg_cluster.h"
#include "server_process.h"
#include "surface_matches.h"

namespace {

using a3d::test::ServerProcess;
namespace pb = articulate3d::v1;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

int64_t unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}
int64_t unix_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

struct Stats {
  std::vector<double> ms;
  double percentile(double p) {
    if (ms.empty()) return 0;
    std::sort(ms.begin(), ms.end());
    return ms[std::min(ms.size() - 1, static_cast<size_t>(p * (ms.size() - 1) + 0.5))];
  }
};

std::string shared_dir() {
  const char* env = std::getenv("A3D_SHARED_DIR");
  return env && *env ? env : A3D_SHARED_DIR_DEFAULT;
}

bool drain(grpc::ClientReader<pb::JobEvent>* reader) {
  pb::JobEvent e;
  while (reader->Read(&e)) {}
  return reader->Finish().ok();
}

pb::JobState state_of(ServerProcess& server, const std::string& id) {
  auto stub = server.stub();
  grpc::ClientContext c;
  pb::GetJobRequest r;
  r.set_job_id(id);
  pb::Job job;
  return stub->GetJob(&c, r, &job).ok() ? job.state() : pb::JOB_STATE_UNSPECIFIED;
}

class Bench {
 public:
  Bench(int clients, double seconds, const std::string& dir) : clients_(clients), seconds_(seconds), dir_(dir) {}

  std::unique_ptr<ServerProcess> server(const std::string& name, const std::string& job_store,
                                        std::vector<std::string> extra = {}) {
    std::vector<std::string> args = {"--diagnostics", "--light-workers", "2", "--max-queue", "1000",
                                     "--log-level", "info"};
    if (!job_store.empty()) {
      for (const char* a : {"--job-store", job_store.c_str(), "--job-store-password-file",
                            cluster_->password_file().c_str()})
        args.push_back(a);
    }
    args.insert(args.end(), extra.begin(), extra.end());
    auto s = std::make_unique<ServerProcess>(dir_ + "/" + name, args);
    if (!s->start()) {
      std::fprintf(stderr, "%s did not start:\n%s\n", name.c_str(), s->log().c_str());
      std::exit(1);
    }
    return s;
  }

  // N clients for S seconds, client i on replica i % replicas.
  void load(const char* config, const char* what, const std::vector<std::unique_ptr<ServerProcess>>& replicas,
            const std::function<bool(pb::Articulate3D::Stub&)>& job) {
    std::atomic<int> errors{0};
    std::vector<Stats> per_client(static_cast<size_t>(clients_));
    const auto until = Clock::now() + std::chrono::milliseconds(static_cast<int64_t>(seconds_ * 1000));
    std::vector<std::thread> threads;
    for (int c = 0; c < clients_; ++c)
      threads.emplace_back([&, c] {
        auto own = replicas[static_cast<size_t>(c) % replicas.size()]->stub();
        while (Clock::now() < until) {
          const auto t = Clock::now();
          if (!job(*own)) ++errors;
          per_client[static_cast<size_t>(c)].ms.push_back(ms_since(t));
        }
      });
    for (auto& t : threads) t.join();
    Stats all;
    for (auto& st : per_client) all.ms.insert(all.ms.end(), st.ms.begin(), st.ms.end());
    std::printf("| %s | %s | %zu | %.1f | %.0f | %.0f | %d |\n", config, what, all.ms.size(),
                all.ms.size() / seconds_, all.percentile(0.5), all.percentile(0.99), errors.load());
    std::fflush(stdout);
  }

  void run_loads(const char* config, const std::vector<std::unique_ptr<ServerProcess>>& replicas) {
    load(config, "Render 2 views 64 px", replicas, [&](pb::Articulate3D::Stub& s) {
      grpc::ClientContext c;
      c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
      return drain(s.Render(&c, render_).get());
    });
    load(config, "SolvePose 2 views 10 it.", replicas, [&](pb::Articulate3D::Stub& s) {
      grpc::ClientContext c;
      c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
      return drain(s.SolvePose(&c, solve_).get());
    });
  }

  void prepare(ServerProcess& server) {
    const std::vector<unsigned char> fox = [] {
      std::FILE* f = std::fopen((shared_dir() + "/assets/khronos/Fox.glb").c_str(), "rb");
      std::vector<unsigned char> out;
      if (!f) return out;
      unsigned char buf[65536];
      size_t n;
      while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.insert(out.end(), buf, buf + n);
      std::fclose(f);
      return out;
    }();
    if (fox.empty()) {
      std::fprintf(stderr, "no Fox.glb under %s/assets/khronos\n", shared_dir().c_str());
      std::exit(1);
    }
    render_.mutable_asset()->set_data(std::string(fox.begin(), fox.end()));
    render_.mutable_asset()->set_filename("Fox.glb");
    render_.mutable_views()->set_views(2);
    render_.mutable_views()->set_size(64);
    // SolvePose correspondences from a rest render's surface buffers (every 7th foreground pixel).
    pb::RenderRequest surface = render_;
    surface.set_surface(true);
    *solve_.mutable_asset() = render_.asset();
    *solve_.mutable_views() = render_.views();
    solve_.set_max_iterations(10);
    auto stub = server.stub();
    grpc::ClientContext context;
    auto reader = stub->Render(&context, surface);
    pb::JobEvent event;
    while (reader->Read(&event))
      if (event.has_view()) a3d::test::add_surface_matches(event.view(), 7, solve_.add_correspondences());
    reader->Finish();
  }

  std::unique_ptr<a3d::test::PgCluster> cluster_ = std::make_unique<a3d::test::PgCluster>();

 private:
  int clients_;
  double seconds_;
  std::string dir_;
  pb::RenderRequest render_;
  pb::SolvePoseRequest solve_;
};

}  // namespace

int main(int argc, char** argv) {
  a3d::tools::Args args(std::vector<std::string>(argv + 1, argv + argc));
  const int clients = args.get_int("clients", 16);
  const double seconds = args.get_double("seconds", 10);
  const int trials = args.get_int("trials", 3);
  const std::string dir = "/tmp/a3d-bench-replicas-" + std::to_string(::getpid());
  Bench bench(clients, seconds, dir);
  std::printf("machine: %u hardware threads; %d clients x %.0f s per row; 2 light workers per replica\n\n",
              std::thread::hardware_concurrency(), clients, seconds);
  std::printf("| store | job | jobs | jobs/s | p50 ms | p99 ms | errors |\n|---|---|---|---|---|---|---|\n");
  {
    std::vector<std::unique_ptr<ServerProcess>> one;
    one.push_back(bench.server("sqlite", ""));
    bench.prepare(*one[0]);
    bench.run_loads("SQLite, 1 replica", one);
  }
  {
    std::vector<std::unique_ptr<ServerProcess>> one;
    one.push_back(bench.server("pg1", bench.cluster_->create_database()));
    bench.run_loads("PostgreSQL, 1 replica", one);
  }
  const std::string shared = bench.cluster_->create_database();
  std::vector<std::unique_ptr<ServerProcess>> three;
  for (const char* name : {"pg3-a", "pg3-b", "pg3-c"}) three.push_back(bench.server(name, shared));
  bench.run_loads("PostgreSQL, 3 replicas", three);

  // Cross-replica event latency: watch a 200-step job from every replica; keep what the
  // replicas that do not run it delivered (the runner's log names the claim).
  {
    pb::DiagnosticRequest job;
    job.set_steps(200);
    job.set_step_ms(10);
    job.mutable_options()->set_job_id("latency");
    job.mutable_options()->set_keep_running_on_disconnect(true);
    std::vector<Stats> delivered(3);
    std::vector<std::thread> watchers;
    std::atomic<int> ready{0};
    std::thread submitter([&] {
      auto s = three[0]->stub();
      grpc::ClientContext c;
      drain(s->RunDiagnostic(&c, job).get());
    });
    while (state_of(*three[0], "latency") == pb::JOB_STATE_UNSPECIFIED) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    for (int r = 0; r < 3; ++r)
      watchers.emplace_back([&, r] {
        auto s = three[static_cast<size_t>(r)]->stub();
        grpc::ClientContext c;
        pb::WatchJobRequest w;
        w.set_job_id("latency");
        auto reader = s->WatchJob(&c, w);
        ++ready;
        pb::JobEvent e;
        while (reader->Read(&e))
          if (e.has_progress()) delivered[static_cast<size_t>(r)].ms.push_back((unix_us() - e.unix_ms() * 1000) / 1000.0);
        reader->Finish();
      });
    submitter.join();
    for (auto& t : watchers) t.join();
    Stats across;
    int runner = -1;
    for (int r = 0; r < 3; ++r) {
      if (three[static_cast<size_t>(r)]->log().find("job=latency claimed") != std::string::npos) {
        runner = r;
        continue;
      }
      // The first events may predate the watch (read from the store, not live): skip 10.
      auto& ms = delivered[static_cast<size_t>(r)].ms;
      across.ms.insert(across.ms.end(), ms.begin() + std::min<size_t>(10, ms.size()), ms.end());
    }
    Stats local = delivered[static_cast<size_t>(std::max(runner, 0))];
    std::printf("\ncross-replica event latency (event written on the runner → WatchJob on another replica): "
                "n=%zu p50 %.2f ms p99 %.2f ms; on the runner itself: p50 %.2f ms p99 %.2f ms\n",
                across.ms.size(), across.percentile(0.5), across.percentile(0.99), local.percentile(0.5),
                local.percentile(0.99));
  }
  three.clear();

  // kill -9 → requeued (lease_s 2: the bound is lease_s + lease_s / 2 = 3 s).
  Stats requeue;
  for (int t = 0; t < trials; ++t) {
    const std::string db = bench.cluster_->create_database();
    auto a = bench.server("kill-a-" + std::to_string(t), db, {"--lease-s", "2", "--interrupted-policy", "requeue"});
    pb::DiagnosticRequest job;
    job.set_steps(1000);
    job.set_step_ms(20);
    job.mutable_options()->set_job_id("victim");
    job.mutable_options()->set_keep_running_on_disconnect(true);
    std::thread submitter([&] {
      auto s = a->stub();
      grpc::ClientContext c;
      drain(s->RunDiagnostic(&c, job).get());
    });
    while (state_of(*a, "victim") != pb::JOB_STATE_RUNNING) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    auto b = bench.server("kill-b-" + std::to_string(t), db, {"--lease-s", "2", "--interrupted-policy", "requeue"});
    std::this_thread::sleep_for(std::chrono::milliseconds(700));  // mid-lease, like a real crash
    const int64_t killed = unix_ms();
    a->signal(SIGKILL);
    a->wait_exit();
    submitter.join();
    int64_t requeued = 0;
    while (!requeued && unix_ms() - killed < 30000) {
      auto s = b->stub();
      grpc::ClientContext c;
      pb::WatchJobRequest w;
      w.set_job_id("victim");
      w.set_after_sequence(0);
      c.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(200));
      auto reader = s->WatchJob(&c, w);
      pb::JobEvent e;
      bool ran = false;
      while (reader->Read(&e)) {
        if (e.has_state() && e.state().state() == pb::JOB_STATE_RUNNING) ran = true;
        if (ran && e.has_state() && e.state().state() == pb::JOB_STATE_QUEUED) requeued = e.unix_ms();
      }
      reader->Finish();
    }
    requeue.ms.push_back(static_cast<double>(requeued - killed));
    grpc::ClientContext c;
    pb::CancelJobRequest cancel;
    cancel.set_job_id("victim");
    pb::Job out;
    b->stub()->CancelJob(&c, cancel, &out);
  }
  std::printf("kill -9 → requeued by the survivor (lease_s 2, %d trials): p50 %.0f ms, max %.0f ms\n", trials,
              requeue.percentile(0.5), requeue.percentile(1.0));
  std::system(("rm -rf " + dir).c_str());
  return 0;
}
