// A server that runs for months (issue 24): storage faults, bounded memory, integrity and the
// codes a client acts on, each against a real articulate3d-server process on 127.0.0.1.
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>
#include <httplib.h>

#include "server_process.h"
#include "stream_helpers.h"
#include "support/test_support.h"

namespace a3d::test {
namespace {

using grpc::health::v1::HealthCheckResponse;

bool contains(const std::string& text, const std::string& needle) {
  return text.find(needle) != std::string::npos;
}

pb::ServerInfo server_info(pb::Articulate3D::Stub& stub) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  pb::ServerInfo info;
  const grpc::Status status = stub.GetServerInfo(&context, {}, &info);
  EXPECT_TRUE(status.ok()) << status.error_message();
  return info;
}

std::unique_ptr<ServerProcess> start_server(const std::string& dir, std::vector<std::string> args,
                                            int64_t file_size_limit = 0) {
  args.push_back("--diagnostics");
  auto server = std::make_unique<ServerProcess>(dir, std::move(args));
  server->limit_file_size(file_size_limit);
  EXPECT_TRUE(server->start()) << server->log();
  return server;
}

// Every file the server writes is capped at 512 KiB, so a 1 MiB result cannot be written, and
// SQLite's write-ahead log (which never reaches its 1000-page checkpoint) fills up after about a
// hundred events: the job store then cannot record anything, as on a full volume.
TEST(StorageFaults, FullVolumeFailsTheJobNotTheServer) {
  const std::string dir = temp_dir("a3d-full");
  auto server = start_server(dir, {"--max-steps", "5000"}, 512 << 10);
  auto stub = server->stub();
  ASSERT_TRUE(run_diagnostic(*stub, diagnostic(2, 0, "small")).status.ok());

  // A result too big for the volume fails that job with RESOURCE_EXHAUSTED naming the volume.
  pb::DiagnosticRequest big = diagnostic(1, 0, "big-result");
  big.set_payload_bytes(1 << 20);
  StreamOutcome out = run_diagnostic(*stub, big);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << out.status.error_message();
  EXPECT_TRUE(contains(out.status.error_message(), "is full")) << out.status.error_message();
  const pb::Job failed = get_job(*stub, "big-result");
  EXPECT_EQ(failed.state(), pb::JOB_STATE_FAILED);
  EXPECT_EQ(failed.error().grpc_code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
  // The half-written temp file is gone, so the volume is not kept full by it.
  for (const auto& entry : std::filesystem::directory_iterator(dir + "/store/results"))
    EXPECT_NE(entry.path().extension(), ".tmp") << entry.path();

  // Now the event log fills up in the middle of a job: that job fails, the process lives.
  StreamOutcome filling = run_diagnostic(*stub, diagnostic(3000, 0, "fills-the-log"));
  EXPECT_EQ(filling.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED)
      << filling.status.error_message();
  EXPECT_TRUE(contains(filling.status.error_message(), "is full")) << filling.status.error_message();
  ASSERT_FALSE(filling.events.empty());
  EXPECT_EQ(filling.events.back().state().state(), pb::JOB_STATE_FAILED);
  EXPECT_TRUE(server->running());

  // Reads go on: the job that finished before the fault, and server info, which says why.
  EXPECT_EQ(get_job(*stub, "small").state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(get_job(*stub, "fills-the-log").state(), pb::JOB_STATE_FAILED);
  const pb::ServerInfo info = server_info(*stub);
  EXPECT_FALSE(info.store_writable());
  EXPECT_TRUE(contains(info.store_detail(), "is full")) << info.store_detail();
  auto channel = server->channel();
  EXPECT_EQ(health(channel, "articulate3d.v1.Articulate3D/store"), HealthCheckResponse::NOT_SERVING);
  EXPECT_EQ(health(channel, ""), HealthCheckResponse::SERVING);

  // New work is refused with the same retryable code, and the server stops cleanly.
  StreamOutcome refused = run_diagnostic(*stub, diagnostic(1, 0, "after-the-fault"));
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_TRUE(contains(refused.status.error_message(), "is full")) << refused.status.error_message();
  server->signal(SIGTERM);
  EXPECT_EQ(server->wait_exit(), 0) << server->log();
}

// The value of an unlabelled gauge in the Prometheus text, -1 if absent.
double gauge(const std::string& text, const std::string& name) {
  const auto at = text.find("\n" + name + " ");
  return at == std::string::npos ? -1 : std::atof(text.c_str() + at + name.size() + 2);
}

std::string scrape(int port) {
  httplib::Client http("127.0.0.1", port);
  http.set_connection_timeout(2);
  http.set_read_timeout(5);
  auto response = http.Get("/metrics");
  return response && response->status == 200 ? response->body : std::string();
}

int metrics_port(const ServerProcess& server) {
  const std::string log = server.log();
  const auto at = log.find("metrics ");
  return at == std::string::npos ? 0 : std::atoi(log.c_str() + at + 8);
}

// Memory holds the queued and running jobs only: after many jobs none is left in memory, and the
// oldest is still served whole from the store (record, event log, inline and chunked result).
TEST(BoundedMemory, FinishedJobsLeaveMemoryAndAreServedFromTheStore) {
  const std::string dir = temp_dir("a3d-memory");
  auto server = start_server(dir, {"--metrics-listen", "127.0.0.1:0", "--light-workers", "2"});
  auto stub = server->stub();
  const int port = metrics_port(*server);
  ASSERT_GT(port, 0) << server->log();
  pb::DiagnosticRequest first = diagnostic(3, 0, "first");
  first.set_payload_bytes(4000);
  const StreamOutcome original = run_diagnostic(*stub, first);
  ASSERT_TRUE(original.status.ok()) << original.status.error_message();
  // A job still running is in memory.
  ASSERT_EQ(run_diagnostic(*stub, diagnostic(1000, 10, "running", true), 2).events.size(), 2u);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "running").state() == pb::JOB_STATE_RUNNING; }));
  EXPECT_EQ(gauge(scrape(port), "a3d_jobs_in_memory"), 1);
  for (int i = 0; i < 60; ++i) {
    pb::DiagnosticRequest r = diagnostic(2, 0);
    r.set_payload_bytes(2000);
    const grpc::Status status = run_diagnostic(*stub, r).status;
    ASSERT_TRUE(status.ok()) << i << ": " << status.error_message();
  }
  EXPECT_EQ(gauge(scrape(port), "a3d_jobs_in_memory"), 1);
  grpc::ClientContext cancel_context;
  pb::CancelJobRequest cancel;
  cancel.set_job_id("running");
  pb::Job cancelled;
  ASSERT_TRUE(stub->CancelJob(&cancel_context, cancel, &cancelled).ok());
  ASSERT_TRUE(eventually([&] { return gauge(scrape(port), "a3d_jobs_in_memory") == 0; }))
      << scrape(port);

  const pb::Job job = get_job(*stub, "first");
  EXPECT_EQ(job.state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(job.last_sequence(), 6);
  grpc::ClientContext watch_context;
  pb::WatchJobRequest watch;
  watch.set_job_id("first");
  auto reader = stub->WatchJob(&watch_context, watch);
  const StreamOutcome replay = drain_stream(watch_context, reader);
  ASSERT_TRUE(replay.status.ok()) << replay.status.error_message();
  ASSERT_EQ(replay.events.size(), original.events.size());
  expect_gap_free(replay.events, 1);
  EXPECT_EQ(replay.events.back().result().diagnostic().payload(),
            original.events.back().result().diagnostic().payload());

  grpc::ClientContext result_context;
  pb::GetResultRequest get;
  get.set_job_id("first");
  auto chunks = stub->GetResult(&result_context, get);
  std::string bytes;
  pb::ResultChunk chunk;
  while (chunks->Read(&chunk)) bytes += chunk.data();
  ASSERT_TRUE(chunks->Finish().ok());
  pb::JobResult result;
  ASSERT_TRUE(result.ParseFromString(bytes));
  EXPECT_EQ(result.diagnostic().payload().size(), 4000u);
  // Re-sending the first request with its id still re-attaches to the stored job.
  const StreamOutcome again = run_diagnostic(*stub, first);
  ASSERT_TRUE(again.status.ok());
  EXPECT_EQ(again.initial_metadata.at("a3d-attached"), "1");
  EXPECT_EQ(gauge(scrape(port), "a3d_jobs_in_memory"), 0);
}

// timeout_s must be a finite number of seconds within max_timeout_s, and it bounds the time in
// the queue as well as the run.
TEST(Timeouts, TimeoutIsValidatedAndEnforcedInTheQueue) {
  const std::string dir = temp_dir("a3d-timeout");
  auto server = start_server(dir, {"--light-workers", "1", "--max-timeout-s", "3600"});
  auto stub = server->stub();
  for (const double bad : {std::numeric_limits<double>::infinity(), 1e300, 3601.0,
                           std::numeric_limits<double>::quiet_NaN(), -1.0}) {
    pb::DiagnosticRequest r = diagnostic(1, 0);
    r.mutable_options()->set_timeout_s(bad);
    const StreamOutcome out = run_diagnostic(*stub, r);
    EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad;
    EXPECT_TRUE(contains(out.status.error_message(), "timeout_s")) << out.status.error_message();
  }
  pb::DiagnosticRequest fine = diagnostic(1, 0);
  fine.mutable_options()->set_timeout_s(3600);
  EXPECT_TRUE(run_diagnostic(*stub, fine).status.ok());

  // The only worker is busy for about 10 s; the queued job's 0.3 s pass while it waits.
  ASSERT_EQ(run_diagnostic(*stub, diagnostic(1000, 10, "blocker", true), 1).events.size(), 1u);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "blocker").state() == pb::JOB_STATE_RUNNING; }));
  pb::DiagnosticRequest waiting = diagnostic(1, 0, "waits", true);
  waiting.mutable_options()->set_timeout_s(0.3);
  const auto submitted = std::chrono::steady_clock::now();
  const StreamOutcome out = run_diagnostic(*stub, waiting);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - submitted).count();
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << out.status.error_message();
  EXPECT_TRUE(contains(out.status.error_message(), "queue")) << out.status.error_message();
  EXPECT_LT(seconds, 3.0);
  const pb::Job job = get_job(*stub, "waits");
  EXPECT_EQ(job.state(), pb::JOB_STATE_FAILED);
  EXPECT_EQ(job.started_unix_ms(), 0);  // it never ran
  EXPECT_EQ(get_job(*stub, "blocker").state(), pb::JOB_STATE_RUNNING);
}

}  // namespace
}  // namespace a3d::test
