// A server that runs for months (issue 24): storage faults, bounded memory, integrity and the
// codes a client acts on, each against a real articulate3d-server process on 127.0.0.1.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <httplib.h>
#include <sqlite3.h>
#include <opencv2/imgcodecs.hpp>

#include "server/asset_store.h"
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

StreamOutcome watch_job(pb::Articulate3D::Stub& stub, const std::string& id);

// A server restarted on the full volume starts read-only and says so, instead of exiting: it
// serves what the store holds, refuses new jobs with RESOURCE_EXHAUSTED, and a job the previous
// process left running is reported INTERRUPTED (from memory: the store cannot take it).
TEST(StorageFaults, RestartOnAFullVolumeStartsReadOnly) {
  const std::string dir = temp_dir("a3d-full-restart");
  const std::vector<std::string> flags = {"--max-steps", "5000", "--light-workers", "2"};
  auto server = start_server(dir, flags, 512 << 10);
  auto stub = server->stub();
  ASSERT_TRUE(run_diagnostic(*stub, diagnostic(2, 0, "small")).status.ok());
  // One 60 s step: it writes nothing while the log fills, so the store keeps it RUNNING.
  ASSERT_EQ(run_diagnostic(*stub, diagnostic(1, 60000, "left-running", true), 1).events.size(), 1u);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "left-running").state() == pb::JOB_STATE_RUNNING; }));
  EXPECT_EQ(run_diagnostic(*stub, diagnostic(3000, 0, "fills-the-log")).status.error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  server->signal(SIGKILL);
  server->wait_exit();

  server = start_server(dir, flags, 512 << 10);
  ASSERT_TRUE(server->running()) << server->log();
  stub = server->stub();
  const pb::ServerInfo info = server_info(*stub);
  EXPECT_FALSE(info.store_writable());
  EXPECT_TRUE(contains(info.store_detail(), "is full")) << info.store_detail();
  EXPECT_EQ(health(server->channel(), "articulate3d.v1.Articulate3D/store"), HealthCheckResponse::NOT_SERVING);
  EXPECT_EQ(get_job(*stub, "small").state(), pb::JOB_STATE_SUCCEEDED);
  const pb::Job left = get_job(*stub, "left-running");
  EXPECT_EQ(left.state(), pb::JOB_STATE_INTERRUPTED);
  EXPECT_TRUE(contains(left.error().message(), "stopped")) << left.error().message();
  const StreamOutcome watched = watch_job(*stub, "left-running");  // ends, instead of waiting forever
  EXPECT_EQ(watched.status.error_code(), grpc::StatusCode::UNAVAILABLE);
  const StreamOutcome refused = run_diagnostic(*stub, diagnostic(1, 0));
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  server->signal(SIGTERM);
  EXPECT_EQ(server->wait_exit(), 0) << server->log();
}

std::string upload_blob(pb::Articulate3D::Stub& stub, size_t bytes, char fill, grpc::Status* status) {
  grpc::ClientContext context;
  pb::AssetRef ref;
  auto writer = stub.UploadAsset(&context, &ref);
  std::string data(bytes, fill);
  for (size_t i = 0; i < data.size(); i += 4099) data[i] = static_cast<char>(i * 7);  // not all alike
  pb::UploadAssetChunk chunk;
  chunk.set_data(data);
  writer->Write(chunk);
  writer->WritesDone();
  *status = writer->Finish();
  return ref.sha256();
}

// A storage quota keeps clients from filling the volume: over max_data_bytes, uploaded assets that
// no job refers to are removed, and when that is not enough new work is refused, naming the quota.
TEST(StorageFaults, DataQuotaEvictsUnreferencedAssetsThenRefusesWork) {
  const std::string dir = temp_dir("a3d-quota");
  auto server = start_server(dir, {"--max-data-bytes", "4194304", "--max-asset-bytes", "2097152",
                                   "--asset-grace-s", "0"});
  auto stub = server->stub();
  grpc::Status status;
  // An asset a stored job refers to is kept, however old.
  std::string fox_sha;
  {
    const std::vector<unsigned char> fox = read_file(shared_path("assets/khronos/Fox.glb"));
    pb::RenderRequest render;
    render.mutable_asset()->set_data(std::string(fox.begin(), fox.end()));
    render.mutable_views()->set_views(1);
    render.mutable_views()->set_size(64);
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    auto reader = stub->Render(&context, render);
    ASSERT_TRUE(drain_stream(context, reader).status.ok());
    fox_sha = a3d::sha256_hex(std::string(fox.begin(), fox.end()));
  }
  std::vector<std::string> assets;
  for (char fill : {'a', 'b', 'c'}) {
    assets.push_back(upload_blob(*stub, 1500000, fill, &status));
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  // Now 4.5 MB of assets no job uses: the next job's admission removes them and runs.
  ASSERT_TRUE(run_diagnostic(*stub, diagnostic(1, 0, "after-uploads")).status.ok());
  for (const std::string& sha : assets)
    EXPECT_FALSE(std::filesystem::exists(dir + "/store/assets/" + sha)) << sha;
  EXPECT_TRUE(std::filesystem::exists(dir + "/store/assets/" + fox_sha));

  // Results are the clients' until they expire: they are not evicted, so work is refused.
  grpc::Status refusal;
  for (int i = 0; i < 6 && refusal.ok(); ++i) {
    pb::DiagnosticRequest r = diagnostic(1, 0, "result-" + std::to_string(i));
    r.set_payload_bytes(1500000);
    refusal = run_diagnostic(*stub, r).status;
  }
  EXPECT_EQ(refusal.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refusal.error_message();
  EXPECT_TRUE(contains(refusal.error_message(), "max_data_bytes 4194304")) << refusal.error_message();
  EXPECT_EQ(get_job(*stub, "result-0").state(), pb::JOB_STATE_SUCCEEDED);  // nothing was lost
  upload_blob(*stub, 1000, 'd', &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << status.error_message();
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
  // The worker lets go of a job just after its final event is out, hence the short wait.
  EXPECT_TRUE(eventually([&] { return gauge(scrape(port), "a3d_jobs_in_memory") == 1; }, std::chrono::seconds(2)))
      << scrape(port);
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

std::string read_result(pb::Articulate3D::Stub& stub, const std::string& id, grpc::Status* status,
                        std::string* chunk_digest = nullptr) {
  grpc::ClientContext context;
  pb::GetResultRequest get;
  get.set_job_id(id);
  auto reader = stub.GetResult(&context, get);
  std::string bytes;
  pb::ResultChunk chunk;
  while (reader->Read(&chunk)) {
    bytes += chunk.data();
    if (chunk_digest) *chunk_digest = chunk.sha256();
  }
  *status = reader->Finish();
  return bytes;
}

StreamOutcome watch_job(pb::Articulate3D::Stub& stub, const std::string& id) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  pb::WatchJobRequest watch;
  watch.set_job_id(id);
  auto reader = stub.WatchJob(&context, watch);
  return drain_stream(context, reader);
}

void overwrite(const std::string& path, std::streamoff at, const std::string& bytes) {
  std::fstream file(path, std::ios::in | std::ios::out | std::ios::binary);
  ASSERT_TRUE(file) << path;
  file.seekp(at);
  file.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// The digest taken when a result is written is checked on every read: 50 overwritten bytes or a
// deleted file are reported as such, and the job's state says FAILED from then on.
TEST(Integrity, CorruptOrMissingResultsAreReportedAndFailTheJob) {
  const std::string dir = temp_dir("a3d-integrity");
  auto server = start_server(dir, {});
  auto stub = server->stub();
  for (const auto& [id, bytes] : std::vector<std::pair<std::string, int>>{
           {"intact", 5000}, {"corrupt-inline", 5000}, {"corrupt-big", 3 << 20}, {"deleted", 5000}}) {
    pb::DiagnosticRequest r = diagnostic(1, 0, id);
    r.set_payload_bytes(bytes);
    ASSERT_TRUE(run_diagnostic(*stub, r).status.ok()) << id;
  }
  const pb::Job intact = get_job(*stub, "intact");
  grpc::Status status;
  std::string chunk_digest;
  const std::string bytes = read_result(*stub, "intact", &status, &chunk_digest);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(intact.result_sha256(), a3d::sha256_hex(bytes));
  EXPECT_EQ(chunk_digest, intact.result_sha256());

  const std::string results = dir + "/store/results/";
  overwrite(results + "corrupt-inline.pb", 1000, std::string(50, 'x'));
  overwrite(results + "corrupt-big.pb", 1 << 20, std::string(50, 'x'));
  std::filesystem::remove(results + "deleted.pb");

  // An inline result is checked before it rides on the final event.
  const StreamOutcome watched = watch_job(*stub, "corrupt-inline");
  EXPECT_EQ(watched.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_TRUE(contains(watched.status.error_message(), "corrupt")) << watched.status.error_message();
  const pb::Job inline_job = get_job(*stub, "corrupt-inline");
  EXPECT_EQ(inline_job.state(), pb::JOB_STATE_FAILED);
  EXPECT_TRUE(contains(inline_job.error().message(), "corrupt")) << inline_job.error().message();

  read_result(*stub, "corrupt-big", &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_TRUE(contains(status.error_message(), "corrupt")) << status.error_message();
  EXPECT_EQ(get_job(*stub, "corrupt-big").state(), pb::JOB_STATE_FAILED);

  // A deleted result: the record says so at once, and the log ends with that failure.
  const pb::Job deleted = get_job(*stub, "deleted");
  EXPECT_EQ(deleted.state(), pb::JOB_STATE_FAILED);
  EXPECT_TRUE(contains(deleted.error().message(), "missing")) << deleted.error().message();
  const StreamOutcome log = watch_job(*stub, "deleted");
  EXPECT_EQ(log.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  ASSERT_FALSE(log.events.empty());
  expect_gap_free(log.events, 1);
  EXPECT_EQ(log.events.back().state().state(), pb::JOB_STATE_FAILED);

  // The intact one is untouched, and the marks survive a restart.
  server->signal(SIGTERM);
  ASSERT_EQ(server->wait_exit(), 0);
  server = start_server(dir, {});
  stub = server->stub();
  EXPECT_EQ(get_job(*stub, "intact").state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(get_job(*stub, "corrupt-big").state(), pb::JOB_STATE_FAILED);
}

void make_sqlite(const std::string& path, const char* sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(db);
  sqlite3_close(db);
}

// A jobs.db that lost its jobs or belongs to something else stops the start (exit 1, a message
// naming it) instead of being silently replaced by an empty store; a store from before the
// application id was stamped still opens; temp files that a crash left are removed.
TEST(Integrity, EmptyOrForeignJobDatabaseIsAStartupError) {
  struct Case {
    const char* name;
    std::function<void(const std::string&)> make;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"empty", [](const std::string& db) { std::ofstream{db}; }, "is empty (0 bytes)"},
      {"not-sqlite", [](const std::string& db) { std::ofstream{db} << std::string(8192, 'z'); },
       "is not a job store database"},
      {"other-sqlite",
       [](const std::string& db) { make_sqlite(db, "CREATE TABLE users (name TEXT); INSERT INTO users VALUES ('a')"); },
       "SQLite database of something else"},
  };
  for (const Case& c : cases) {
    const std::string dir = temp_dir(std::string("a3d-db-") + c.name);
    std::filesystem::create_directories(dir + "/store");
    c.make(dir + "/store/jobs.db");
    ServerProcess server(dir, {"--diagnostics"});
    EXPECT_FALSE(server.start()) << c.name;
    EXPECT_EQ(server.exit_code(), 1) << c.name << "\n" << server.log();
    EXPECT_TRUE(contains(server.log(), c.message)) << c.name << "\n" << server.log();
    EXPECT_TRUE(contains(server.log(), "jobs.db")) << server.log();
  }

  const std::string dir = temp_dir("a3d-db-legacy");
  std::filesystem::create_directories(dir + "/store/results");
  std::filesystem::create_directories(dir + "/store/assets");
  make_sqlite(dir + "/store/jobs.db",
              "CREATE TABLE jobs (id TEXT PRIMARY KEY, state INTEGER NOT NULL, created_ms INTEGER NOT NULL,"
              " finished_ms INTEGER NOT NULL DEFAULT 0, digest TEXT NOT NULL, request BLOB NOT NULL,"
              " info BLOB NOT NULL);"
              "CREATE TABLE events (job_id TEXT NOT NULL, seq INTEGER NOT NULL, event BLOB NOT NULL,"
              " PRIMARY KEY (job_id, seq)) WITHOUT ROWID");
  std::ofstream(dir + "/store/results/crashed.pb.tmp") << "half a result";
  std::ofstream(dir + "/store/assets/.upload-1-2") << "half an asset";
  auto server = start_server(dir, {});
  EXPECT_FALSE(std::filesystem::exists(dir + "/store/results/crashed.pb.tmp"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/store/assets/.upload-1-2"));
  auto stub = server->stub();
  ASSERT_TRUE(run_diagnostic(*stub, diagnostic(1, 0, "after-upgrade")).status.ok());
  server->signal(SIGTERM);
  ASSERT_EQ(server->wait_exit(), 0);
  server = start_server(dir, {});  // now stamped with the application id, and still ours
  EXPECT_EQ(get_job(*server->stub(), "after-upgrade").state(), pb::JOB_STATE_SUCCEEDED);
}

// A job interrupted by a server stop runs again when the same request comes back under its id;
// before, the id answered UNAVAILABLE forever and a retrying client looped.
TEST(Codes, InterruptedJobRunsAgainUnderItsId) {
  const std::string dir = temp_dir("a3d-rerun");
  auto server = start_server(dir, {});
  auto stub = server->stub();
  const pb::DiagnosticRequest request = diagnostic(1000, 20, "cut-short", true);
  ASSERT_EQ(run_diagnostic(*stub, request, 3).events.size(), 3u);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "cut-short").state() == pb::JOB_STATE_RUNNING; }));
  server->signal(SIGKILL);
  server->wait_exit();
  server = start_server(dir, {});
  stub = server->stub();
  ASSERT_EQ(get_job(*stub, "cut-short").state(), pb::JOB_STATE_INTERRUPTED);

  // Different work under the id is still refused, naming the id.
  const StreamOutcome other = run_diagnostic(*stub, diagnostic(2, 0, "cut-short"));
  EXPECT_EQ(other.status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
  EXPECT_TRUE(contains(other.status.error_message(), "cut-short")) << other.status.error_message();
  // The same work (other per-call options are fine) runs from the start.
  pb::DiagnosticRequest again = request;
  again.mutable_options()->set_priority(3);
  const StreamOutcome rerun = run_diagnostic(*stub, again, 4);
  ASSERT_EQ(rerun.events.size(), 4u);
  EXPECT_EQ(rerun.initial_metadata.at("a3d-attached"), "0");
  expect_gap_free(rerun.events, 1);
  EXPECT_EQ(rerun.events[0].state().state(), pb::JOB_STATE_QUEUED);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "cut-short").state() == pb::JOB_STATE_RUNNING; }));
}

// Ids given to look a job up are checked like ids given to create one: a 10 KB or binary id is
// INVALID_ARGUMENT with a short message, not echoed whole into a NOT_FOUND status.
TEST(Codes, LookupsRefuseMalformedJobIds) {
  auto server = start_server(temp_dir("a3d-ids"), {});
  auto stub = server->stub();
  for (const std::string& id : {std::string(10000, 'a'), std::string("bad\x01id"), std::string()}) {
    grpc::Status status;
    get_job(*stub, id, &status);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << id.size();
    EXPECT_TRUE(contains(status.error_message(), "job_id")) << status.error_message();
    EXPECT_LT(status.error_message().size(), 200u);
    const StreamOutcome watched = watch_job(*stub, id);
    EXPECT_EQ(watched.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    read_result(*stub, id, &status);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    grpc::ClientContext cancel_context;
    pb::CancelJobRequest cancel;
    cancel.set_job_id(id);
    pb::Job job;
    EXPECT_EQ(stub->CancelJob(&cancel_context, cancel, &job).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
  grpc::Status status;
  get_job(*stub, "never-submitted", &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST(Codes, ServerInfoNamesTheNewLimits) {
  auto server = start_server(temp_dir("a3d-limits"), {"--max-more-prompts", "7", "--max-timeout-s", "600",
                                                      "--max-texture-pixels", "4194304"});
  auto stub = server->stub();
  const pb::ServerInfo info = server_info(*stub);
  EXPECT_EQ(info.limits().max_more_prompts(), 7);
  EXPECT_EQ(info.limits().max_timeout_s(), 600);
  EXPECT_EQ(info.limits().max_job_id_chars(), 64);
  EXPECT_EQ(info.limits().max_texture_pixels(), 4194304);
  EXPECT_TRUE(info.store_writable());
  EXPECT_EQ(info.store_detail(), "");
}

// proto3 refuses strings that are not UTF-8 before any handler runs; the client gets
// INVALID_ARGUMENT with a message (it was INTERNAL with none), for a submission and a look-up.
TEST(Codes, InvalidUtf8IsAnInvalidArgumentWithAMessage) {
  auto server = start_server(temp_dir("a3d-utf8"), {});
  auto stub = server->stub();
  const std::string bad = "caf\xc3\x28";  // a broken two-byte sequence
  const StreamOutcome out = run_diagnostic(*stub, diagnostic(1, 0, bad));
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << out.status.error_message();
  EXPECT_TRUE(contains(out.status.error_message(), "UTF-8")) << out.status.error_message();
  grpc::Status status;
  get_job(*stub, bad, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(contains(status.error_message(), "GetJob")) << status.error_message();
  // The server goes on serving valid requests.
  EXPECT_TRUE(run_diagnostic(*stub, diagnostic(1, 0, "fine")).status.ok());
}

// An asset over one of the loader's limits fails the same way every time: INVALID_ARGUMENT, not
// the RESOURCE_EXHAUSTED of a full queue that tells a client to retry.
TEST(Codes, AssetLimitsArePermanentRefusals) {
  auto server = start_server(temp_dir("a3d-asset-limit"), {});
  auto stub = server->stub();
  std::string gltf = R"({"asset":{"version":"2.0"},"images":[)";
  for (int i = 0; i < 65; ++i) gltf += std::string(i ? "," : "") + R"({"uri":"data:image/png;base64,AAAA"})";
  gltf += "]}";
  pb::RenderRequest request;
  request.mutable_asset()->set_data(gltf);
  request.mutable_asset()->set_filename("many-images.gltf");
  request.mutable_views()->set_views(1);
  request.mutable_views()->set_size(64);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  auto reader = stub->Render(&context, request);
  const StreamOutcome out = drain_stream(context, reader);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << out.status.error_message();
  EXPECT_TRUE(contains(out.status.error_message(), "65 images")) << out.status.error_message();
}

// A job belongs to the token that created it: another token sees NOT_FOUND for it (and cannot
// cancel it, list it, or take its id) unless it holds the admin scope; this survives a restart.
TEST(Ownership, JobsBelongToTheTokenThatCreatedThem) {
  const std::string dir = temp_dir("a3d-owners");
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/tokens") << "alice-token-1 run\nbob-token-22 run\nadmin-token-3 admin\n";
  auto server = start_server(dir, {"--auth-tokens-file", dir + "/tokens"});
  auto stub = server->stub();
  auto as = [](grpc::ClientContext& context, const std::string& token) {
    context.AddMetadata("authorization", "Bearer " + token);
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  };
  auto run_as = [&](const std::string& token, const pb::DiagnosticRequest& r, size_t stop_after = 0) {
    grpc::ClientContext context;
    as(context, token);
    auto reader = stub->RunDiagnostic(&context, r);
    return drain_stream(context, reader, stop_after);
  };
  auto get_as = [&](const std::string& token, const std::string& id) {
    grpc::ClientContext context;
    as(context, token);
    pb::GetJobRequest request;
    request.set_job_id(id);
    pb::Job job;
    const grpc::Status status = stub->GetJob(&context, request, &job);
    return std::make_pair(status, job);
  };
  auto list_as = [&](const std::string& token) {
    grpc::ClientContext context;
    as(context, token);
    pb::ListJobsResponse response;
    EXPECT_TRUE(stub->ListJobs(&context, {}, &response).ok());
    std::set<std::string> ids;
    for (const pb::Job& j : response.jobs()) ids.insert(j.id());
    return ids;
  };
  auto cancel_as = [&](const std::string& token, const std::string& id) {
    grpc::ClientContext context;
    as(context, token);
    pb::CancelJobRequest request;
    request.set_job_id(id);
    pb::Job job;
    return stub->CancelJob(&context, request, &job);
  };

  ASSERT_TRUE(run_as("alice-token-1", diagnostic(2, 0, "alice-done")).status.ok());
  ASSERT_EQ(run_as("alice-token-1", diagnostic(1000, 20, "alice-running", true), 2).events.size(), 2u);
  const StreamOutcome bobs = run_as("bob-token-22", diagnostic(1, 0));
  ASSERT_TRUE(bobs.status.ok()) << bobs.status.error_message();
  const std::string bob_job = bobs.initial_metadata.at("a3d-job-id");

  for (int restart = 0; restart < 2; ++restart) {
    EXPECT_EQ(get_as("bob-token-22", "alice-done").first.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_TRUE(get_as("alice-token-1", "alice-done").first.ok());
    EXPECT_TRUE(get_as("admin-token-3", "alice-done").first.ok());
    EXPECT_EQ(get_as("alice-token-1", bob_job).first.error_code(), grpc::StatusCode::NOT_FOUND);
    {
      grpc::ClientContext context;
      as(context, "bob-token-22");
      pb::WatchJobRequest watch;
      watch.set_job_id("alice-done");
      auto reader = stub->WatchJob(&context, watch);
      EXPECT_EQ(drain_stream(context, reader).status.error_code(), grpc::StatusCode::NOT_FOUND);
      grpc::ClientContext result_context;
      as(result_context, "bob-token-22");
      pb::GetResultRequest get;
      get.set_job_id("alice-done");
      auto chunks = stub->GetResult(&result_context, get);
      pb::ResultChunk chunk;
      while (chunks->Read(&chunk)) {}
      EXPECT_EQ(chunks->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
    }
    EXPECT_EQ(list_as("bob-token-22"), std::set<std::string>{bob_job});
    EXPECT_EQ(list_as("alice-token-1"), (std::set<std::string>{"alice-done", "alice-running"}));
    EXPECT_EQ(list_as("admin-token-3"), (std::set<std::string>{"alice-done", "alice-running", bob_job}));
    // Bob can neither take Alice's id nor re-attach to her job by re-sending her request.
    const StreamOutcome squat = run_as("bob-token-22", diagnostic(2, 0, "alice-done"));
    EXPECT_EQ(squat.status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
    EXPECT_TRUE(contains(squat.status.error_message(), "taken")) << squat.status.error_message();
    if (restart == 0) {
      EXPECT_EQ(cancel_as("bob-token-22", "alice-running").error_code(), grpc::StatusCode::NOT_FOUND);
      EXPECT_EQ(get_as("alice-token-1", "alice-running").second.state(), pb::JOB_STATE_RUNNING);
      EXPECT_TRUE(cancel_as("admin-token-3", "alice-running").ok());
      ASSERT_TRUE(eventually([&] {
        return get_as("alice-token-1", "alice-running").second.state() == pb::JOB_STATE_CANCELLED;
      }));
      server->signal(SIGTERM);
      ASSERT_EQ(server->wait_exit(), 0);
      server = start_server(dir, {"--auth-tokens-file", dir + "/tokens"});
      stub = server->stub();
    }
  }
}

// Idle connections to /metrics (opened, nothing sent) cannot starve a scrape: the autoscaler
// reads this endpoint. With cpp-httplib's defaults, 12 of them held all 8 pool threads for 5 s.
TEST(MetricsEndpoint, IdleConnectionsDoNotStarveAScrape) {
  auto server = start_server(temp_dir("a3d-idle"), {"--metrics-listen", "127.0.0.1:0"});
  const int port = metrics_port(*server);
  ASSERT_GT(port, 0) << server->log();
  std::vector<int> idle;
  for (int i = 0; i < 12; ++i) {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<uint16_t>(port));
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
    idle.push_back(fd);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the server has accepted them
  const auto start = std::chrono::steady_clock::now();
  const std::string body = scrape(port);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_TRUE(contains(body, "a3d_queue_depth")) << body;
  EXPECT_LT(seconds, 1.0);
  // And an idle connection is closed by the server within its 1 s read timeout.
  char byte;
  timeval timeout{3, 0};
  ::setsockopt(idle.front(), SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);
  const auto wait_start = std::chrono::steady_clock::now();
  EXPECT_EQ(::recv(idle.front(), &byte, 1, 0), 0);  // orderly close, not the 3 s timeout
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - wait_start).count(), 2.0);
  for (int fd : idle) ::close(fd);
}

std::string slurp_file(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// With TLS on, a plaintext port serves the health statuses (and nothing else) for Kubernetes'
// gRPC probes, which cannot present client certificates; it follows the drain like the TLS one.
TEST(HealthPort, PlaintextHealthOnlyPortWhenTlsIsOn) {
  const std::string d = temp_dir("a3d-health-port");
  std::filesystem::create_directories(d);
  const std::string make_cert = "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost"
                                " -addext subjectAltName=DNS:localhost -keyout " + d + "/server.key -out " +
                                d + "/server.pem >/dev/null 2>&1";
  ASSERT_EQ(std::system(make_cert.c_str()), 0);
  ServerProcess server(d, {"--diagnostics", "--tls-cert-file", d + "/server.pem", "--tls-key-file",
                           d + "/server.key", "--health-listen", "127.0.0.1:0", "--drain-grace-s", "20"});
  server.start(/*wait_for_health=*/false);
  ASSERT_GT(server.port(), 0) << server.log();
  ASSERT_TRUE(eventually([&] { return contains(server.log(), "health port "); })) << server.log();
  const std::string log = server.log();
  const int health_port = std::atoi(log.c_str() + log.find("health port ") + 12);
  ASSERT_GT(health_port, 0) << log;
  auto plain = grpc::CreateChannel("127.0.0.1:" + std::to_string(health_port), grpc::InsecureChannelCredentials());
  ASSERT_TRUE(eventually([&] { return health(plain, "") == HealthCheckResponse::SERVING; })) << server.log();
  EXPECT_EQ(health(plain, "articulate3d.v1.Articulate3D"), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(plain, "articulate3d.v1.Articulate3D/store"), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(plain, "articulate3d.v1.Articulate3D/diagnostic"), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(plain, "articulate3d.v1.Articulate3D/generate"), HealthCheckResponse::NOT_SERVING);
  {
    // Only health: the service itself is not on the plaintext port.
    auto stub = pb::Articulate3D::NewStub(plain);
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(3));
    pb::ServerInfo info;
    EXPECT_EQ(stub->GetServerInfo(&context, {}, &info).error_code(), grpc::StatusCode::UNIMPLEMENTED);
  }
  // A job over TLS keeps the drain going while the probe port reports it.
  grpc::SslCredentialsOptions trust;
  trust.pem_root_certs = slurp_file(d + "/server.pem");
  auto stub = pb::Articulate3D::NewStub(server.channel(grpc::SslCredentials(trust), "localhost"));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  auto reader = stub->RunDiagnostic(&context, diagnostic(100, 20, "keeps-draining"));
  pb::JobEvent event;
  bool running = false;
  while (!running && reader->Read(&event))
    running = event.has_state() && event.state().state() == pb::JOB_STATE_RUNNING;
  ASSERT_TRUE(running);
  server.signal(SIGTERM);
  EXPECT_TRUE(eventually([&] { return health(plain, "articulate3d.v1.Articulate3D") == HealthCheckResponse::NOT_SERVING; }))
      << server.log();
  while (reader->Read(&event)) {}
  EXPECT_TRUE(reader->Finish().ok());
  EXPECT_EQ(server.wait_exit(), 0) << server.log();
}

// Server-chosen ids are 128 random bits from OpenSSL's CSPRNG.
TEST(Ownership, ServerJobIdsAreLongAndRandom) {
  auto server = start_server(temp_dir("a3d-job-ids"), {});
  auto stub = server->stub();
  std::set<std::string> ids;
  for (int i = 0; i < 20; ++i) {
    const StreamOutcome out = run_diagnostic(*stub, diagnostic(1, 0));
    ASSERT_TRUE(out.status.ok());
    const std::string id = out.initial_metadata.at("a3d-job-id");
    ASSERT_EQ(id.size(), 34u) << id;
    EXPECT_EQ(id.rfind("j-", 0), 0u) << id;
    EXPECT_EQ(id.find_first_not_of("0123456789abcdef", 2), std::string::npos) << id;
    ids.insert(id);
  }
  EXPECT_EQ(ids.size(), 20u);
}

std::string base64(const std::vector<uchar>& bytes) {
  static const char* kAlphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (size_t i = 0; i < bytes.size(); i += 3) {
    const uint32_t n = (uint32_t{bytes[i]} << 16) | (i + 1 < bytes.size() ? uint32_t{bytes[i + 1]} << 8 : 0) |
                       (i + 2 < bytes.size() ? uint32_t{bytes[i + 2]} : 0);
    out += kAlphabet[(n >> 18) & 63];
    out += kAlphabet[(n >> 12) & 63];
    out += i + 1 < bytes.size() ? kAlphabet[(n >> 6) & 63] : '=';
    out += i + 2 < bytes.size() ? kAlphabet[n & 63] : '=';
  }
  return out;
}

// A decompression bomb: three zero-filled 2048² PNGs (a few KB each) decode to 12.6 million
// pixels, over a limit of 8 million summed per asset, though each image is within the per-side
// limit. The third image is refused from its header, before it is decoded.
TEST(DecodedSize, TexturePixelsAreSummedPerAsset) {
  auto server = start_server(temp_dir("a3d-bomb"), {"--max-texture-pixels", "8388608"});
  auto stub = server->stub();
  std::vector<uchar> png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat::zeros(2048, 2048, CV_8UC1), png));
  ASSERT_LT(png.size(), 64u << 10);
  const std::string uri = "data:image/png;base64," + base64(png);
  std::string gltf = R"({"asset":{"version":"2.0"},"images":[)";
  for (int i = 0; i < 3; ++i) gltf += std::string(i ? "," : "") + R"({"uri":")" + uri + R"("})";
  gltf += "]}";
  pb::RenderRequest request;
  request.mutable_asset()->set_data(gltf);
  request.mutable_asset()->set_filename("bomb.gltf");
  request.mutable_views()->set_views(1);
  request.mutable_views()->set_size(64);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  auto reader = stub->Render(&context, request);
  const StreamOutcome out = drain_stream(context, reader);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << out.status.error_message();
  EXPECT_TRUE(contains(out.status.error_message(), "image 2 (2048x2048) takes the decoded textures to 12582912 pixels, the limit is 8388608"))
      << out.status.error_message();
}

}  // namespace
}  // namespace a3d::test
