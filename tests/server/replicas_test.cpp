// Several articulate3d-server processes sharing one PostgreSQL job store (a throw-away cluster,
// see pg_cluster.h), on loopback: any replica accepts, runs, answers for and cancels any job;
// a replica killed with SIGKILL loses its running job to another within the lease bound; the
// queue limit holds for the deployment; bad database settings stop the start with a clear error.
#include <csignal>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "pg_cluster.h"
#include "server_process.h"
#include "stream_helpers.h"
#include "server/asset_store.h"
#include "support/test_support.h"

namespace a3d::test {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kLeaseS = 2.0;

class Replicas : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_NO_THROW(cluster_ = std::make_unique<PgCluster>());
    uri_ = cluster_->create_database();
    dir_ = temp_dir("a3d-replicas");
  }
  // A replica of the deployment; `extra` are further flags.
  std::unique_ptr<ServerProcess> replica(const std::string& name, std::vector<std::string> extra = {}) {
    std::vector<std::string> args = {"--job-store", uri_, "--job-store-password-file",
                                     cluster_->password_file(), "--diagnostics",
                                     "--lease-s", std::to_string(kLeaseS), "--light-workers", "2",
                                     "--heavy-slots", "0", "--drain-grace-s", "1"};
    args.insert(args.end(), extra.begin(), extra.end());
    return std::make_unique<ServerProcess>(dir_ + "/" + name, args);
  }
  std::unique_ptr<ServerProcess> started(const std::string& name, std::vector<std::string> extra = {}) {
    auto r = replica(name, std::move(extra));
    EXPECT_TRUE(r->start()) << name << " did not start:\n" << r->log();
    return r;
  }

  std::unique_ptr<PgCluster> cluster_;
  std::string uri_;
  std::string dir_;
};

// Submits without waiting: the stream runs in a thread (the client keeps it open).
struct Submitted {
  std::thread thread;
  StreamOutcome outcome;
  void join() {
    if (thread.joinable()) thread.join();
  }
  ~Submitted() { join(); }
};

std::unique_ptr<Submitted> submit(ServerProcess& server, const pb::DiagnosticRequest& request,
                                  int deadline_ms = 60000) {
  auto s = std::make_unique<Submitted>();
  s->thread = std::thread([&server, request, deadline_ms, out = s.get()] {
    auto stub = server.stub();
    out->outcome = run_diagnostic(*stub, request, 0, deadline_ms);
  });
  return s;
}

StreamOutcome watch(ServerProcess& server, const std::string& id, int64_t after = 0) {
  auto stub = server.stub();
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  pb::WatchJobRequest request;
  request.set_job_id(id);
  request.set_after_sequence(after);
  auto reader = stub->WatchJob(&context, request);
  return drain_stream(context, reader);
}

pb::JobState state_of(ServerProcess& server, const std::string& id) {
  auto stub = server.stub();
  grpc::Status status;
  const pb::Job job = get_job(*stub, id, &status);
  return status.ok() ? job.state() : pb::JOB_STATE_UNSPECIFIED;
}

int endings(const std::vector<pb::JobEvent>& events) {
  int n = 0;
  for (const auto& e : events)
    n += e.has_state() && (e.state().state() == pb::JOB_STATE_SUCCEEDED ||
                           e.state().state() == pb::JOB_STATE_FAILED ||
                           e.state().state() == pb::JOB_STATE_CANCELLED ||
                           e.state().state() == pb::JOB_STATE_INTERRUPTED);
  return n;
}

std::string result_of(ServerProcess& server, const std::string& id, grpc::Status* status) {
  auto stub = server.stub();
  grpc::ClientContext context;
  pb::GetResultRequest request;
  request.set_job_id(id);
  auto reader = stub->GetResult(&context, request);
  std::string bytes;
  pb::ResultChunk chunk;
  while (reader->Read(&chunk)) bytes += chunk.data();
  *status = reader->Finish();
  return bytes;
}

// Submit on A, watch on B (live, then again from an offset), fetch the result on C.
TEST_F(Replicas, AJobSubmittedOnAIsWatchedOnBAndFetchedOnC) {
  auto a = started("a"), b = started("b"), c = started("c");
  ASSERT_TRUE(a->running() && b->running() && c->running());
  pb::DiagnosticRequest request = diagnostic(12, 80, "across", /*keep_running=*/true);
  request.set_payload_bytes(200000);
  auto submitted = submit(*a, request);
  ASSERT_TRUE(eventually([&] { return state_of(*b, "across") != pb::JOB_STATE_UNSPECIFIED; }));
  const StreamOutcome live = watch(*b, "across");
  ASSERT_TRUE(live.status.ok()) << live.status.error_message();
  expect_gap_free(live.events, 1);
  ASSERT_FALSE(live.events.empty());
  EXPECT_EQ(live.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
  int progress = 0;
  for (const auto& e : live.events) progress += e.has_progress();
  EXPECT_EQ(progress, 12) << "B streamed every step of the job";
  EXPECT_EQ(endings(live.events), 1);

  const StreamOutcome resumed = watch(*b, "across", 5);
  ASSERT_TRUE(resumed.status.ok());
  ASSERT_FALSE(resumed.events.empty());
  EXPECT_EQ(resumed.events.front().sequence(), 6);
  EXPECT_EQ(resumed.events.size(), live.events.size() - 5);

  submitted->join();
  ASSERT_TRUE(submitted->outcome.status.ok()) << submitted->outcome.status.error_message();
  EXPECT_EQ(submitted->outcome.events.size(), live.events.size()) << "A's own stream saw the same log";

  grpc::Status status;
  const std::string bytes = result_of(*c, "across", &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  pb::JobResult result;
  ASSERT_TRUE(result.ParseFromString(bytes));
  EXPECT_EQ(result.diagnostic().steps(), 12);
  EXPECT_EQ(result.diagnostic().payload().size(), 200000u);
  EXPECT_EQ(state_of(*c, "across"), pb::JOB_STATE_SUCCEEDED);

  auto stub = c->stub();
  grpc::ClientContext context;
  pb::ListJobsRequest list;
  pb::ListJobsResponse listed;
  ASSERT_TRUE(stub->ListJobs(&context, list, &listed).ok());
  ASSERT_EQ(listed.jobs_size(), 1);
  EXPECT_EQ(listed.jobs(0).id(), "across");
}

// A cancel sent to C stops the job wherever it runs within about one step.
TEST_F(Replicas, ACancelThroughAnyReplicaStopsTheJobWithinAStep) {
  auto a = started("a"), b = started("b"), c = started("c");
  auto submitted = submit(*a, diagnostic(400, 50, "long", /*keep_running=*/true));
  ASSERT_TRUE(eventually([&] { return state_of(*b, "long") == pb::JOB_STATE_RUNNING; }));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto sent = Clock::now();
  {
    auto stub = c->stub();
    grpc::ClientContext context;
    pb::CancelJobRequest request;
    request.set_job_id("long");
    pb::Job job;
    const grpc::Status status = stub->CancelJob(&context, request, &job);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  ASSERT_TRUE(eventually([&] { return state_of(*b, "long") == pb::JOB_STATE_CANCELLED; },
                         std::chrono::seconds(5)));
  const double took = std::chrono::duration<double>(Clock::now() - sent).count();
  EXPECT_LT(took, 1.0) << "the cancel took " << took << " s to land";
  submitted->join();
  ASSERT_FALSE(submitted->outcome.events.empty());
  EXPECT_EQ(submitted->outcome.events.back().state().state(), pb::JOB_STATE_CANCELLED);
  expect_gap_free(submitted->outcome.events, 1);
  EXPECT_EQ(submitted->outcome.status.error_code(), grpc::StatusCode::CANCELLED);
}

// kill -9 of the replica running a job: a survivor finds the expired lease and requeues the job
// (interrupted_policy requeue), runs it to the end, and the result is written once.
TEST_F(Replicas, AKilledReplicasJobIsRequeuedWithinTheLeaseBound) {
  auto a = started("a", {"--interrupted-policy", "requeue"});
  auto submitted = submit(*a, diagnostic(40, 100, "survivor", /*keep_running=*/true), 120000);
  ASSERT_TRUE(eventually([&] { return state_of(*a, "survivor") == pb::JOB_STATE_RUNNING; }));
  auto b = started("b", {"--interrupted-policy", "requeue"});  // started after: A holds the job
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const int64_t killed_unix_ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                                     std::chrono::system_clock::now().time_since_epoch()).count();
  a->signal(SIGKILL);
  a->wait_exit();
  submitted->join();  // A's stream broke with it
  // Recovery: the lease expires (at most lease_s after the last renewal), a sweep finds it (every
  // lease_s / 2), and B's worker claims it again. The watch ends only when the job ends.
  const StreamOutcome log = watch(*b, "survivor");
  ASSERT_TRUE(log.status.ok()) << log.status.error_message();
  expect_gap_free(log.events, 1);
  int queued = 0, running = 0;
  double requeued_after = -1;
  for (const auto& e : log.events) {
    if (!e.has_state()) continue;
    queued += e.state().state() == pb::JOB_STATE_QUEUED;
    running += e.state().state() == pb::JOB_STATE_RUNNING;
  }
  EXPECT_EQ(queued, 2) << "submitted, then requeued";
  EXPECT_EQ(running, 2) << "ran on A, then on B";
  EXPECT_EQ(endings(log.events), 1);
  EXPECT_EQ(log.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
  // When the requeue event was written, against the kill (both on this machine's clock).
  for (size_t i = 1; i < log.events.size(); ++i)
    if (log.events[i].has_state() && log.events[i].state().state() == pb::JOB_STATE_QUEUED)
      requeued_after = (log.events[i].unix_ms() - killed_unix_ms) / 1000.0;
  EXPECT_GT(requeued_after, 0);
  EXPECT_LT(requeued_after, 1.5 * kLeaseS + 1.0) << "requeued " << requeued_after << " s after the kill";
  grpc::Status status;
  const std::string bytes = result_of(*b, "survivor", &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  pb::JobResult result;
  ASSERT_TRUE(result.ParseFromString(bytes));
  EXPECT_EQ(result.diagnostic().steps(), 40);
  std::printf("[ measure ] requeued %.2f s after kill -9 (lease_s %.1f)\n", requeued_after, kLeaseS);
}

// interrupted_policy report: the killed replica's job ends INTERRUPTED instead, as after a
// restart of a single server.
TEST_F(Replicas, AKilledReplicasJobIsReportedInterruptedUnderTheReportPolicy) {
  auto a = started("a");
  auto submitted = submit(*a, diagnostic(100, 100, "lost", /*keep_running=*/true), 120000);
  ASSERT_TRUE(eventually([&] { return state_of(*a, "lost") == pb::JOB_STATE_RUNNING; }));
  auto b = started("b");
  const auto killed = Clock::now();
  a->signal(SIGKILL);
  a->wait_exit();
  submitted->join();
  ASSERT_TRUE(eventually([&] { return state_of(*b, "lost") == pb::JOB_STATE_INTERRUPTED; },
                         std::chrono::seconds(10)));
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - killed).count(), 1.5 * kLeaseS + 1.0);
  const StreamOutcome log = watch(*b, "lost");
  expect_gap_free(log.events, 1);
  EXPECT_EQ(endings(log.events), 1);
  EXPECT_NE(log.events.back().state().error().message().find("stopped renewing its lease"), std::string::npos);
}

// Two replicas starting at once on an empty database: both migrate-or-wait and serve.
TEST_F(Replicas, TwoReplicasStartTogetherOnAnEmptyDatabase) {
  auto a = replica("a"), b = replica("b");
  bool a_ok = false, b_ok = false;
  std::thread ta([&] { a_ok = a->start(); }), tb([&] { b_ok = b->start(); });
  ta.join();
  tb.join();
  EXPECT_TRUE(a_ok) << a->log();
  EXPECT_TRUE(b_ok) << b->log();
  auto stub = b->stub();
  EXPECT_EQ(run_diagnostic(*stub, diagnostic(2, 1)).events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
}

// 32 clients spread over three replicas: every job succeeds, once, with a gap-free log.
TEST_F(Replicas, ThirtyTwoClientsOverThreeReplicasWithoutErrors) {
  std::vector<std::unique_ptr<ServerProcess>> replicas;
  for (const char* name : {"a", "b", "c"}) replicas.push_back(started(name));
  constexpr int kClients = 32;
  std::vector<StreamOutcome> outcomes(kClients);
  std::vector<std::thread> clients;
  for (int i = 0; i < kClients; ++i)
    clients.emplace_back([&, i] {
      auto stub = replicas[i % 3]->stub();
      outcomes[i] = run_diagnostic(*stub, diagnostic(4, 20, "client-" + std::to_string(i)), 0, 60000);
    });
  for (auto& t : clients) t.join();
  for (int i = 0; i < kClients; ++i) {
    SCOPED_TRACE(i);
    EXPECT_TRUE(outcomes[i].status.ok()) << outcomes[i].status.error_message();
    if (!outcomes[i].status.ok() || outcomes[i].events.empty()) continue;
    expect_gap_free(outcomes[i].events, 1);
    EXPECT_EQ(endings(outcomes[i].events), 1);
    EXPECT_EQ(outcomes[i].events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
  }
  for (auto& r : replicas) {
    const std::string log = r->log();
    // Text log lines are "TIMESTAMP LEVEL message": no replica logged an error.
    std::istringstream lines(log);
    for (std::string line; std::getline(lines, line);) {
      const size_t space = line.find(' ');
      EXPECT_NE(line.compare(space == std::string::npos ? 0 : space + 1, 6, "error "), 0) << line;
    }
    if (HasFailure()) std::printf("--- replica log tail:\n%s\n", log.substr(log.size() > 3000 ? log.size() - 3000 : 0).c_str());
  }
}

// max_queue counts the deployment's queue: with both replicas' workers busy and the queue
// full, a submission to either replica is refused with the retry hint.
TEST_F(Replicas, TheQueueLimitHoldsForTheWholeDeployment) {
  auto a = started("a", {"--light-workers", "1", "--max-queue", "2"});
  auto b = started("b", {"--light-workers", "1", "--max-queue", "2"});
  std::vector<std::unique_ptr<Submitted>> busy;
  auto count = [&](pb::JobState state) {
    int n = 0;
    for (size_t i = 0; i < busy.size(); ++i) n += state_of(*a, "busy-" + std::to_string(i)) == state;
    return n;
  };
  // Two run (one per replica's only worker), then two wait: the deployment's queue is full.
  for (int i = 0; i < 2; ++i) busy.push_back(submit(i % 2 ? *b : *a, diagnostic(100, 50, "busy-" + std::to_string(i), true)));
  ASSERT_TRUE(eventually([&] { return count(pb::JOB_STATE_RUNNING) == 2; }));
  for (int i = 2; i < 4; ++i) busy.push_back(submit(i % 2 ? *b : *a, diagnostic(100, 50, "busy-" + std::to_string(i), true)));
  ASSERT_TRUE(eventually([&] { return count(pb::JOB_STATE_QUEUED) == 2; }));
  for (ServerProcess* target : {a.get(), b.get()}) {
    auto stub = target->stub();
    const StreamOutcome refused = run_diagnostic(*stub, diagnostic(1, 1));
    EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_NE(refused.status.error_message().find("queue of the deployment is full (2 jobs)"), std::string::npos)
        << refused.status.error_message();
    EXPECT_NE(refused.status.error_message().find("retry in about"), std::string::npos);
  }
  for (int i = 0; i < 4; ++i) {
    auto stub = a->stub();
    grpc::ClientContext context;
    pb::CancelJobRequest request;
    request.set_job_id("busy-" + std::to_string(i));
    pb::Job job;
    EXPECT_TRUE(stub->CancelJob(&context, request, &job).ok());
  }
}

// A database that cannot be reached, or refuses the password, stops the start: non-zero exit,
// and the log names the setting.
TEST_F(Replicas, BadDatabaseSettingsStopTheStartWithAClearError) {
  std::ofstream(dir_ + "/wrong") << "not-the-password\n";
  auto wrong = std::make_unique<ServerProcess>(
      dir_ + "/wrong-password", std::vector<std::string>{"--job-store", uri_, "--job-store-password-file", dir_ + "/wrong"});
  EXPECT_FALSE(wrong->start());
  EXPECT_NE(wrong->exit_code(), 0);
  EXPECT_NE(wrong->log().find("job_store: cannot connect to PostgreSQL"), std::string::npos) << wrong->log();
  EXPECT_NE(wrong->log().find("password authentication failed"), std::string::npos) << wrong->log();

  auto nowhere = std::make_unique<ServerProcess>(
      dir_ + "/nowhere", std::vector<std::string>{"--job-store", "postgresql:///x?host=" + dir_ + "&port=5432",
                                                  "--job-store-password-file", cluster_->password_file()});
  EXPECT_FALSE(nowhere->start());
  EXPECT_NE(nowhere->exit_code(), 0);
  EXPECT_NE(nowhere->log().find("job_store: cannot connect to PostgreSQL"), std::string::npos) << nowhere->log();
}

// The database goes away: the store's health turns NOT_SERVING and new jobs are refused
// UNAVAILABLE (nothing is accepted that cannot be recorded); when it is back, the replica
// recovers by itself.
TEST_F(Replicas, LosingTheDatabaseRefusesNewJobsUntilItIsBack) {
  auto a = started("a");
  auto stub = a->stub();
  ASSERT_TRUE(run_diagnostic(*stub, diagnostic(1, 1)).status.ok());
  const std::string store_service = "articulate3d.v1.Articulate3D/store";
  cluster_->stop();
  const StreamOutcome refused = run_diagnostic(*stub, diagnostic(1, 1));
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::UNAVAILABLE) << refused.status.error_message();
  EXPECT_NE(refused.status.error_message().find("PostgreSQL"), std::string::npos) << refused.status.error_message();
  EXPECT_TRUE(eventually([&] {
    return health(a->channel(), store_service) == grpc::health::v1::HealthCheckResponse::NOT_SERVING;
  }));
  cluster_->start();
  EXPECT_TRUE(eventually([&] {
    return health(a->channel(), store_service) == grpc::health::v1::HealthCheckResponse::SERVING;
  }, std::chrono::seconds(20)));
  const StreamOutcome after = run_diagnostic(*stub, diagnostic(2, 1));
  ASSERT_TRUE(after.status.ok()) << after.status.error_message();
  EXPECT_EQ(after.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
}

// Assets live in the shared store: an asset sent inline to A, and one uploaded to A, are run by B
// (A's only worker is busy, so B claims both jobs), which reads them from the database.
TEST_F(Replicas, AssetsSentToOneReplicaAreUsedByAnother) {
  const std::vector<unsigned char> file = read_file(shared_path("assets/khronos/Fox.glb"));
  const std::string glb(file.begin(), file.end());
  auto a = started("a", {"--light-workers", "1"});
  auto busy = submit(*a, diagnostic(400, 50, "busy", /*keep_running=*/true));
  ASSERT_TRUE(eventually([&] { return state_of(*a, "busy") == pb::JOB_STATE_RUNNING; }));
  auto b = started("b", {"--light-workers", "1"});
  pb::AssetRef ref;
  {
    auto stub = a->stub();
    grpc::ClientContext context;
    auto writer = stub->UploadAsset(&context, &ref);
    pb::UploadAssetChunk chunk;
    chunk.set_data(glb);
    ASSERT_TRUE(writer->Write(chunk));
    writer->WritesDone();
    const grpc::Status status = writer->Finish();
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  EXPECT_EQ(ref.sha256(), a3d::sha256_hex(glb));
  auto render = [&](ServerProcess& server, pb::RenderRequest request) {
    request.mutable_views()->set_views(1);
    request.mutable_views()->set_size(32);
    auto stub = server.stub();
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
    auto reader = stub->Render(&context, request);
    return drain_stream(context, reader);
  };
  pb::RenderRequest inline_request;
  inline_request.mutable_asset()->set_data(glb);
  inline_request.mutable_asset()->set_filename("Fox.glb");
  const StreamOutcome sent_inline = render(*a, inline_request);
  ASSERT_TRUE(sent_inline.status.ok()) << sent_inline.status.error_message();
  EXPECT_EQ(sent_inline.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);

  pb::RenderRequest by_digest;
  by_digest.mutable_asset()->set_sha256(ref.sha256());
  const StreamOutcome uploaded = render(*b, by_digest);
  ASSERT_TRUE(uploaded.status.ok()) << uploaded.status.error_message();
  EXPECT_EQ(uploaded.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_NE(b->log().find("claimed from the shared queue"), std::string::npos);
  EXPECT_EQ(state_of(*b, "busy"), pb::JOB_STATE_RUNNING) << "A was busy all along";
  auto stub = b->stub();
  grpc::ClientContext context;
  pb::CancelJobRequest cancel;
  cancel.set_job_id("busy");
  pb::Job job;
  EXPECT_TRUE(stub->CancelJob(&context, cancel, &job).ok());
}

}  // namespace
}  // namespace a3d::test
