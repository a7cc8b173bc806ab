// End-to-end tests of articulate3d-server: a real process on 127.0.0.1, real gRPC clients. The
// diagnostic stage (synthetic timed steps through the real queue, store and event log) drives
// the job machinery; stages that are wired (render) are tested on shared assets.
#include <csignal>
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>
#include <grpcpp/generic/generic_stub.h>
#include <httplib.h>

#include "server/asset_store.h"
#include "server_process.h"
#include "stream_helpers.h"
#include "surface_matches.h"
#include "support/test_support.h"

namespace a3d::test {
namespace {

using grpc::health::v1::HealthCheckResponse;

std::string metadata_value(const std::map<std::string, std::string>& md, const std::string& key) {
  auto it = md.find(key);
  return it == md.end() ? "" : it->second;
}

class ServerTest : public ::testing::Test {
 protected:
  std::unique_ptr<ServerProcess> start(std::vector<std::string> args = {}, std::string dir = "") {
    if (dir.empty()) dir = temp_dir("a3d-server");
    args.push_back("--diagnostics");
    auto server = std::make_unique<ServerProcess>(dir, args);
    EXPECT_TRUE(server->start()) << server->log();
    return server;
  }
};

// ---------------------------------------------------------------------------------------------

TEST_F(ServerTest, ServerInfoReportsStagesLimitsAndHealth) {
  auto server = start({"--max-views", "12", "--heavy-slots", "1", "--light-workers", "3"});
  auto stub = server->stub();
  grpc::ClientContext context;
  pb::ServerInfo info;
  ASSERT_TRUE(stub->GetServerInfo(&context, {}, &info).ok());
  EXPECT_EQ(info.api_version(), "articulate3d.v1");
  EXPECT_EQ(info.limits().max_views(), 12);
  EXPECT_EQ(info.light_workers(), 3);
  EXPECT_FALSE(info.auth_required());
  std::map<std::string, pb::StageInfo> stages;
  for (const auto& s : info.stages()) stages[s.name()] = s;
  for (const char* name : {"render", "generate", "keypoints", "solve", "articulate", "diagnostic"})
    ASSERT_TRUE(stages.count(name)) << name;
  EXPECT_TRUE(stages["diagnostic"].serving());
  EXPECT_FALSE(stages["generate"].serving());
  EXPECT_FALSE(stages["generate"].detail().empty());
  // Per-stage health matches what server info says.
  auto ch = server->channel();
  EXPECT_EQ(health(ch, ""), HealthCheckResponse::SERVING);
  EXPECT_EQ(health(ch, "articulate3d.v1.Articulate3D"), HealthCheckResponse::SERVING);
  for (const auto& [name, stage] : stages)
    EXPECT_EQ(health(ch, "articulate3d.v1.Articulate3D/" + name),
              stage.serving() ? HealthCheckResponse::SERVING : HealthCheckResponse::NOT_SERVING)
        << name;
}

TEST_F(ServerTest, StageThatIsNotServingAnswersUnavailable) {
  auto server = start();
  auto stub = server->stub();
  grpc::ClientContext context;
  pb::GenerateRequest request;
  request.set_target_prompt("a dog sitting");
  auto reader = stub->Generate(&context, request);
  StreamOutcome out = drain_stream(context, reader);
  EXPECT_TRUE(out.events.empty());
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_NE(out.status.error_message().find("generate"), std::string::npos) << out.status.error_message();
}

TEST_F(ServerTest, JobLifecycleEventsInOrderAndInlineResult) {
  auto server = start();
  auto stub = server->stub();
  pb::DiagnosticRequest request = diagnostic(5, 5);
  request.set_payload_bytes(1000);
  StreamOutcome out = run_diagnostic(*stub, request);
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  // queued, running, 5 progress, succeeded
  ASSERT_EQ(out.events.size(), 8u);
  expect_gap_free(out.events, 1);
  EXPECT_EQ(out.events[0].state().state(), pb::JOB_STATE_QUEUED);
  EXPECT_EQ(out.events[1].state().state(), pb::JOB_STATE_RUNNING);
  for (int i = 0; i < 5; ++i) {
    ASSERT_TRUE(out.events[2 + i].has_progress());
    EXPECT_EQ(out.events[2 + i].progress().step(), i + 1);
    EXPECT_EQ(out.events[2 + i].progress().total(), 5);
    EXPECT_GE(out.events[2 + i].progress().eta_s(), 0.0);
  }
  const pb::JobEvent& last = out.events.back();
  EXPECT_EQ(last.state().state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(last.result().diagnostic().steps(), 5);
  EXPECT_EQ(last.result().diagnostic().payload().size(), 1000u);
  const std::string id = metadata_value(out.initial_metadata, "a3d-job-id");
  EXPECT_EQ(id, last.job_id());

  pb::Job job = get_job(*stub, id);
  EXPECT_EQ(job.state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(job.last_sequence(), 8);
  EXPECT_GT(job.finished_unix_ms(), 0);

  grpc::ClientContext list_context;
  pb::ListJobsRequest list;
  list.add_states(pb::JOB_STATE_SUCCEEDED);
  pb::ListJobsResponse jobs;
  ASSERT_TRUE(stub->ListJobs(&list_context, list, &jobs).ok());
  ASSERT_EQ(jobs.jobs_size(), 1);
  EXPECT_EQ(jobs.jobs(0).id(), id);
}

TEST_F(ServerTest, BigResultIsChunkedAndReassembles) {
  auto server = start({"--result-chunk-bytes", "65536"});
  auto stub = server->stub();
  pb::DiagnosticRequest request = diagnostic(1, 0);
  request.set_payload_bytes(3 << 20);  // over the 1 MiB inline limit
  StreamOutcome out = run_diagnostic(*stub, request);
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  const pb::JobEvent& last = out.events.back();
  EXPECT_FALSE(last.has_result());
  EXPECT_GT(last.result_bytes(), 3 << 20);

  grpc::ClientContext context;
  pb::GetResultRequest get;
  get.set_job_id(last.job_id());
  auto reader = stub->GetResult(&context, get);
  std::string bytes;
  std::string digest;
  pb::ResultChunk chunk;
  int chunks = 0;
  while (reader->Read(&chunk)) {
    EXPECT_EQ(chunk.offset(), static_cast<int64_t>(bytes.size()));
    EXPECT_LE(chunk.data().size(), 65536u);
    bytes += chunk.data();
    digest = chunk.sha256();
    ++chunks;
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_GT(chunks, 48);
  EXPECT_EQ(static_cast<int64_t>(bytes.size()), last.result_bytes());
  EXPECT_EQ(a3d::sha256_hex(bytes), digest);
  pb::JobResult result;
  ASSERT_TRUE(result.ParseFromString(bytes));
  const std::string& payload = result.diagnostic().payload();
  ASSERT_EQ(payload.size(), 3u << 20);
  for (size_t i = 0; i < payload.size(); i += 4099)
    ASSERT_EQ(static_cast<unsigned char>(payload[i]), (i * 131 + 7) % 251) << i;
}

TEST_F(ServerTest, DisconnectThenWatchJobResumesWithoutLosingEvents) {
  auto server = start();
  auto stub = server->stub();
  // The client names the job and lets it outlive the stream.
  const pb::DiagnosticRequest request = diagnostic(20, 20, "resume-me", /*keep_running=*/true);
  StreamOutcome first = run_diagnostic(*stub, request, /*stop_after=*/4);
  ASSERT_EQ(first.events.size(), 4u);
  expect_gap_free(first.events, 1);

  grpc::ClientContext context;
  pb::WatchJobRequest watch;
  watch.set_job_id("resume-me");
  watch.set_after_sequence(first.events.back().sequence());
  auto reader = stub->WatchJob(&context, watch);
  StreamOutcome rest = drain_stream(context, reader);
  ASSERT_TRUE(rest.status.ok()) << rest.status.error_message();
  ASSERT_FALSE(rest.events.empty());
  expect_gap_free(rest.events, 5);
  EXPECT_EQ(rest.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(rest.events.size() + 4, 23u);  // queued, running, 20 steps, succeeded

  // Re-sending the same request with the same id re-attaches and replays the whole log.
  StreamOutcome again = run_diagnostic(*stub, request);
  ASSERT_TRUE(again.status.ok());
  EXPECT_EQ(metadata_value(again.initial_metadata, "a3d-attached"), "1");
  EXPECT_EQ(again.events.size(), 23u);
  expect_gap_free(again.events, 1);

  // The same id for different work is refused as the proto says: ALREADY_EXISTS, naming the id.
  StreamOutcome other = run_diagnostic(*stub, diagnostic(3, 1, "resume-me"));
  EXPECT_EQ(other.status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
  EXPECT_NE(other.status.error_message().find("'resume-me' already names a different request"), std::string::npos)
      << other.status.error_message();
}

TEST_F(ServerTest, ClientDisconnectCancelsJobByDefault) {
  auto server = start();
  auto stub = server->stub();
  StreamOutcome out = run_diagnostic(*stub, diagnostic(500, 20, "goes-away"), 3);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::CANCELLED);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "goes-away").state() == pb::JOB_STATE_CANCELLED; }));
}

TEST_F(ServerTest, CancelJobStopsWithinOneStepAndFreesTheSlot) {
  // One heavy slot: the second heavy job can only run once the first one let go of it.
  auto server = start({"--heavy-slots", "1"});
  auto stub = server->stub();
  pb::DiagnosticRequest long_job = diagnostic(1000, 30, "long", true);
  long_job.set_heavy(true);
  grpc::ClientContext context;
  auto reader = stub->RunDiagnostic(&context, long_job);
  pb::JobEvent event;
  while (reader->Read(&event))
    if (event.has_progress() && event.progress().step() == 3) break;
  // The server's newest event when it took the cancel: measured from there, not from what this
  // client had read (a loaded machine may deliver the stream a few steps late).
  pb::Job at_cancel;
  {
    grpc::ClientContext cancel_context;
    pb::CancelJobRequest cancel;
    cancel.set_job_id("long");
    ASSERT_TRUE(stub->CancelJob(&cancel_context, cancel, &at_cancel).ok());
  }
  int steps_after_cancel = 0;
  pb::JobState final_state = pb::JOB_STATE_UNSPECIFIED;
  while (reader->Read(&event)) {
    if (event.has_progress() && event.sequence() > at_cancel.last_sequence()) ++steps_after_cancel;
    if (event.has_state()) final_state = event.state().state();
  }
  const grpc::Status status = reader->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_EQ(final_state, pb::JOB_STATE_CANCELLED);
  EXPECT_LE(steps_after_cancel, 1);  // at most the step in flight completed

  pb::DiagnosticRequest next = diagnostic(2, 1);
  next.set_heavy(true);
  StreamOutcome second = run_diagnostic(*stub, next, 0, 10000);
  EXPECT_TRUE(second.status.ok()) << second.status.error_message();
}

TEST_F(ServerTest, QueueFullIsResourceExhaustedWithRetryHint) {
  auto server = start({"--light-workers", "1", "--max-queue", "2"});
  auto stub = server->stub();
  std::vector<std::thread> clients;
  // One running (keeps the worker busy), two queued.
  for (const char* id : {"busy", "q1", "q2"}) {
    StreamOutcome out = run_diagnostic(*stub, diagnostic(1000, 10, id, true), 1);
    ASSERT_EQ(out.events.size(), 1u) << id;
    if (std::string(id) == "busy")
      ASSERT_TRUE(eventually([&] { return get_job(*stub, "busy").state() == pb::JOB_STATE_RUNNING; }));
  }
  grpc::ClientContext context;
  auto reader = stub->RunDiagnostic(&context, diagnostic(1, 1, "refused"));
  StreamOutcome out = drain_stream(context, reader);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(out.status.error_message().find("queue is full"), std::string::npos);
  const auto& trailers = context.GetServerTrailingMetadata();
  EXPECT_EQ(trailers.count("a3d-retry-after-s"), 1u);
  grpc::Status missing;
  get_job(*stub, "refused", &missing);
  EXPECT_EQ(missing.error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServerTest, PriorityDecidesWhichQueuedJobRunsFirst) {
  auto server = start({"--light-workers", "1"});
  auto stub = server->stub();
  ASSERT_EQ(run_diagnostic(*stub, diagnostic(150, 10, "blocker", true), 1).events.size(), 1u);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "blocker").state() == pb::JOB_STATE_RUNNING; }));
  pb::DiagnosticRequest low = diagnostic(1, 1, "low", true);
  low.mutable_options()->set_priority(-5);
  pb::DiagnosticRequest high = diagnostic(1, 1, "high", true);
  high.mutable_options()->set_priority(5);
  ASSERT_EQ(run_diagnostic(*stub, low, 1).events.size(), 1u);
  ASSERT_EQ(run_diagnostic(*stub, high, 1).events.size(), 1u);
  // Job.queue_position: the place in the order the worker takes them (1 = next), 0 once running.
  ASSERT_EQ(get_job(*stub, "blocker").state(), pb::JOB_STATE_RUNNING);  // 1.5 s of steps
  EXPECT_EQ(get_job(*stub, "blocker").queue_position(), 0);
  EXPECT_EQ(get_job(*stub, "high").queue_position(), 1);
  EXPECT_EQ(get_job(*stub, "low").queue_position(), 2);
  {
    grpc::ClientContext context;
    pb::ListJobsRequest request;
    request.add_states(pb::JOB_STATE_QUEUED);
    pb::ListJobsResponse listed;
    ASSERT_TRUE(stub->ListJobs(&context, request, &listed).ok());
    std::map<std::string, int> positions;
    for (const pb::Job& j : listed.jobs()) positions[j.id()] = j.queue_position();
    EXPECT_EQ(positions, (std::map<std::string, int>{{"high", 1}, {"low", 2}}));
  }
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "low").state() == pb::JOB_STATE_SUCCEEDED; }));
  EXPECT_EQ(get_job(*stub, "low").queue_position(), 0);
  EXPECT_LT(get_job(*stub, "high").started_unix_ms(), get_job(*stub, "low").started_unix_ms());
}

TEST_F(ServerTest, DeadlineIsHonoured) {
  auto server = start();
  auto stub = server->stub();
  StreamOutcome out = run_diagnostic(*stub, diagnostic(1000, 10, "late"), 0, /*deadline_ms=*/300);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  // The job itself stops too (its token carries the call's deadline).
  ASSERT_TRUE(eventually([&] {
    const pb::Job job = get_job(*stub, "late");
    return job.state() == pb::JOB_STATE_FAILED || job.state() == pb::JOB_STATE_CANCELLED;
  }));
  // options.timeout_s bounds a detached job the same way.
  pb::DiagnosticRequest timed = diagnostic(1000, 10, "timed", true);
  timed.mutable_options()->set_timeout_s(0.2);
  StreamOutcome t = run_diagnostic(*stub, timed);
  EXPECT_EQ(t.status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << t.status.error_message();
  EXPECT_EQ(get_job(*stub, "timed").state(), pb::JOB_STATE_FAILED);
}

TEST_F(ServerTest, BadInputsAreInvalidArgumentNamingTheProblem) {
  auto server = start({"--max-steps", "100", "--max-message-bytes", "2097152", "--max-asset-bytes", "1048576"});
  auto stub = server->stub();
  auto expect_invalid = [&](const pb::DiagnosticRequest& r, const std::string& needle) {
    StreamOutcome out = run_diagnostic(*stub, r);
    EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << needle;
    EXPECT_NE(out.status.error_message().find(needle), std::string::npos) << out.status.error_message();
  };
  expect_invalid(diagnostic(0, 1), "steps");
  expect_invalid(diagnostic(101, 1), "steps 101");
  expect_invalid(diagnostic(1, -1), "step_ms");
  expect_invalid(diagnostic(1, 1, "bad id!"), "job_id");
  expect_invalid(diagnostic(1, 1, std::string(65, 'a')), "job_id");

  grpc::ClientContext watch_context;
  pb::WatchJobRequest watch;
  watch.set_job_id("nope");
  auto reader = stub->WatchJob(&watch_context, watch);
  EXPECT_EQ(drain_stream(watch_context, reader).status.error_code(), grpc::StatusCode::NOT_FOUND);

  // An upload over max_asset_bytes, in chunks that are each within the message limit.
  grpc::ClientContext upload_context;
  pb::AssetRef ref;
  auto writer = stub->UploadAsset(&upload_context, &ref);
  pb::UploadAssetChunk chunk;
  chunk.set_data(std::string(600 << 10, 'x'));
  writer->Write(chunk);
  writer->Write(chunk);
  writer->WritesDone();
  grpc::Status status = writer->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("max_asset_bytes"), std::string::npos) << status.error_message();

  // A single message over max_message_bytes is refused by the transport before any handler.
  grpc::ClientContext big_context;
  pb::DiagnosticRequest big = diagnostic(1, 1);
  big.mutable_options()->set_job_id(std::string(3 << 20, 'a'));
  auto big_reader = stub->RunDiagnostic(&big_context, big);
  EXPECT_EQ(drain_stream(big_context, big_reader).status.error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
}

TEST_F(ServerTest, UploadAssetIsContentAddressed) {
  auto server = start();
  auto stub = server->stub();
  const std::vector<unsigned char> file = read_file(shared_path("assets/khronos/Fox.glb"));
  const std::string bytes(file.begin(), file.end());
  auto upload = [&](const std::string& declared_sha) {
    grpc::ClientContext context;
    pb::AssetRef ref;
    auto writer = stub->UploadAsset(&context, &ref);
    for (size_t offset = 0; offset < bytes.size(); offset += 50000) {
      pb::UploadAssetChunk chunk;
      if (offset == 0) {
        chunk.set_total_bytes(static_cast<int64_t>(bytes.size()));
        chunk.set_sha256(declared_sha);
      }
      chunk.set_data(bytes.substr(offset, 50000));
      writer->Write(chunk);
    }
    writer->WritesDone();
    return std::make_pair(writer->Finish(), ref);
  };
  const std::string digest = a3d::sha256_hex(bytes);
  auto [status, ref] = upload(digest);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(ref.sha256(), digest);
  EXPECT_EQ(ref.size_bytes(), static_cast<int64_t>(bytes.size()));
  EXPECT_FALSE(ref.already_present());
  auto [again, ref2] = upload("");
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(ref2.already_present());
  auto [wrong, ref3] = upload(std::string(64, '0'));
  EXPECT_EQ(wrong.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(ServerTest, BearerTokensAreRequiredAndScoped) {
  const std::string dir = temp_dir("a3d-auth");
  std::ofstream(dir + "/tokens") << "# test tokens\nreader-token-123 read\nrunner-token-456 run\n";
  auto server = start({"--auth-tokens-file", dir + "/tokens"}, dir);
  auto stub = server->stub();
  auto call = [&](const std::string& token) {
    grpc::ClientContext context;
    if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
    auto reader = stub->RunDiagnostic(&context, diagnostic(1, 1));
    return drain_stream(context, reader).status;
  };
  EXPECT_EQ(call("").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(call("wrong-token-000").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(call("reader-token-123").error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_TRUE(call("runner-token-456").ok());
  grpc::ClientContext info_context;
  info_context.AddMetadata("authorization", "Bearer reader-token-123");
  pb::ServerInfo info;
  ASSERT_TRUE(stub->GetServerInfo(&info_context, {}, &info).ok());
  EXPECT_TRUE(info.auth_required());
  // Probes need no token.
  EXPECT_EQ(health(server->channel(), ""), HealthCheckResponse::SERVING);
}

std::string run_command(const std::string& command) {
  const int rc = std::system((command + " >/dev/null 2>&1").c_str());
  return rc == 0 ? "" : "failed: " + command;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST_F(ServerTest, TlsAndMutualTls) {
  const std::string d = temp_dir("a3d-tls");
  // A throwaway CA, a server certificate for localhost and a client certificate.
  const std::string san = d + "/san.cnf";
  std::ofstream(san) << "subjectAltName=DNS:localhost,IP:127.0.0.1\n";
  for (const std::string& c : {
           "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=a3d-test-ca -keyout " + d + "/ca.key -out " + d + "/ca.pem",
           "openssl req -newkey rsa:2048 -nodes -subj /CN=localhost -keyout " + d + "/server.key -out " + d + "/server.csr",
           "openssl x509 -req -in " + d + "/server.csr -CA " + d + "/ca.pem -CAkey " + d + "/ca.key -CAcreateserial -days 1 -extfile " + san + " -out " + d + "/server.pem",
           "openssl req -newkey rsa:2048 -nodes -subj /CN=client -keyout " + d + "/client.key -out " + d + "/client.csr",
           "openssl x509 -req -in " + d + "/client.csr -CA " + d + "/ca.pem -CAkey " + d + "/ca.key -CAcreateserial -days 1 -out " + d + "/client.pem"})
    ASSERT_EQ(run_command(c), "");

  auto info_ok = [](const std::shared_ptr<grpc::Channel>& channel) {
    auto stub = pb::Articulate3D::NewStub(channel);
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(3));
    pb::ServerInfo info;
    return stub->GetServerInfo(&context, {}, &info).ok() && info.tls();
  };
  grpc::SslCredentialsOptions trust;
  trust.pem_root_certs = slurp(d + "/ca.pem");
  {
    ServerProcess server(d + "/tls", {"--tls-cert-file", d + "/server.pem", "--tls-key-file", d + "/server.key"});
    // The readiness probe of ServerProcess is plaintext, so only the port file is awaited.
    server.start(/*wait_for_health=*/false);
    ASSERT_GT(server.port(), 0) << server.log();
    EXPECT_TRUE(info_ok(server.channel(grpc::SslCredentials(trust), "localhost")));
    EXPECT_FALSE(info_ok(server.channel(grpc::InsecureChannelCredentials())));
  }
  {
    ServerProcess server(d + "/mtls", {"--tls-cert-file", d + "/server.pem", "--tls-key-file", d + "/server.key",
                                       "--tls-client-ca-file", d + "/ca.pem"});
    server.start(/*wait_for_health=*/false);
    ASSERT_GT(server.port(), 0) << server.log();
    EXPECT_FALSE(info_ok(server.channel(grpc::SslCredentials(trust), "localhost")));
    grpc::SslCredentialsOptions with_cert = trust;
    with_cert.pem_private_key = slurp(d + "/client.key");
    with_cert.pem_cert_chain = slurp(d + "/client.pem");
    EXPECT_TRUE(info_ok(server.channel(grpc::SslCredentials(with_cert), "localhost")));
  }
}

TEST_F(ServerTest, KillNineThenRestartKeepsResultsAndReportsInterrupted) {
  const std::string dir = temp_dir("a3d-crash");
  auto server = start({}, dir);
  auto stub = server->stub();
  pb::DiagnosticRequest done = diagnostic(3, 1, "finished");
  done.set_payload_bytes(2 << 20);
  ASSERT_TRUE(run_diagnostic(*stub, done).status.ok());
  ASSERT_EQ(run_diagnostic(*stub, diagnostic(1000, 50, "in-flight", true), 4).events.size(), 4u);
  ASSERT_TRUE(eventually([&] { return get_job(*stub, "in-flight").state() == pb::JOB_STATE_RUNNING; }));
  server->signal(SIGKILL);
  server->wait_exit();

  server = start({}, dir);
  stub = server->stub();
  EXPECT_EQ(get_job(*stub, "finished").state(), pb::JOB_STATE_SUCCEEDED);
  grpc::ClientContext context;
  pb::GetResultRequest get;
  get.set_job_id("finished");
  auto reader = stub->GetResult(&context, get);
  std::string bytes;
  pb::ResultChunk chunk;
  while (reader->Read(&chunk)) bytes += chunk.data();
  ASSERT_TRUE(reader->Finish().ok());
  pb::JobResult result;
  ASSERT_TRUE(result.ParseFromString(bytes));
  EXPECT_EQ(result.diagnostic().payload().size(), 2u << 20);

  const pb::Job interrupted = get_job(*stub, "in-flight");
  EXPECT_EQ(interrupted.state(), pb::JOB_STATE_INTERRUPTED);
  EXPECT_NE(interrupted.error().message().find("stopped"), std::string::npos);
  // Its log is intact and ends with the INTERRUPTED state; the stream says UNAVAILABLE.
  grpc::ClientContext watch_context;
  pb::WatchJobRequest watch;
  watch.set_job_id("in-flight");
  auto watch_reader = stub->WatchJob(&watch_context, watch);
  StreamOutcome log = drain_stream(watch_context, watch_reader);
  EXPECT_EQ(log.status.error_code(), grpc::StatusCode::UNAVAILABLE);
  ASSERT_GE(log.events.size(), 5u);
  expect_gap_free(log.events, 1);
  EXPECT_EQ(log.events.back().state().state(), pb::JOB_STATE_INTERRUPTED);
}

TEST_F(ServerTest, SigtermDrainsHealthFlipsAndRunningJobFinishes) {
  auto server = start({"--drain-grace-s", "20"});
  auto stub = server->stub();
  auto ch = server->channel();
  grpc::ClientContext context;
  auto reader = stub->RunDiagnostic(&context, diagnostic(60, 20, "draining"));
  // Signal only once the job runs: a job still queued when the drain begins is interrupted, not finished.
  pb::JobEvent event;
  bool running = false;
  while (!running && reader->Read(&event))
    running = event.has_state() && event.state().state() == pb::JOB_STATE_RUNNING;
  ASSERT_TRUE(running);
  server->signal(SIGTERM);
  ASSERT_TRUE(eventually([&] { return health(ch, "") == HealthCheckResponse::NOT_SERVING; })) << server->log();
  // New work is refused while draining.
  StreamOutcome refused = run_diagnostic(*stub, diagnostic(1, 1));
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::UNAVAILABLE);
  pb::JobState final_state = pb::JOB_STATE_UNSPECIFIED;
  while (reader->Read(&event))
    if (event.has_state()) final_state = event.state().state();
  EXPECT_TRUE(reader->Finish().ok());
  EXPECT_EQ(final_state, pb::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(server->wait_exit(), 0) << server->log();
}

TEST_F(ServerTest, DrainPastGraceInterruptsRunningJob) {
  const std::string dir = temp_dir("a3d-drain");
  auto server = start({"--drain-grace-s", "0.2"}, dir);
  auto stub = server->stub();
  ASSERT_EQ(run_diagnostic(*stub, diagnostic(1000, 50, "too-long", true), 3).events.size(), 3u);
  server->signal(SIGTERM);
  EXPECT_EQ(server->wait_exit(), 0) << server->log();
  server = start({}, dir);
  stub = server->stub();
  EXPECT_EQ(get_job(*stub, "too-long").state(), pb::JOB_STATE_INTERRUPTED);
}

TEST_F(ServerTest, MetricsEndpointServesPrometheusText) {
  const std::string dir = temp_dir("a3d-metrics");
  auto server = start({"--metrics-listen", "127.0.0.1:0"}, dir);
  auto stub = server->stub();
  ASSERT_TRUE(run_diagnostic(*stub, diagnostic(2, 1)).status.ok());
  // The metrics port is logged at start-up ("metrics <port>").
  const std::string log = server->log();
  const auto at = log.find("metrics ");
  ASSERT_NE(at, std::string::npos) << log;
  const int port = std::atoi(log.c_str() + at + 8);
  ASSERT_GT(port, 0) << log;
  httplib::Client http("127.0.0.1", port);
  auto response = http.Get("/metrics");
  ASSERT_TRUE(response);
  EXPECT_EQ(response->status, 200);
  EXPECT_NE(response->body.find("a3d_jobs_finished_total{kind=\"diagnostic\",state=\"succeeded\"} 1"),
            std::string::npos)
      << response->body;
  EXPECT_NE(response->body.find("a3d_queue_depth{pool=\"heavy\"} 0"), std::string::npos);
  EXPECT_NE(response->body.find("a3d_stage_steps_total{stage=\"diagnostic\"} 2"), std::string::npos);
}

TEST_F(ServerTest, ReflectionListsAndDescribesEveryService) {
  auto server = start();
  grpc::GenericStub generic(server->channel());
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  grpc::CompletionQueue cq;
  auto call = generic.PrepareCall(&context, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
  void* tag = nullptr;
  bool ok = false;
  call->StartCall(reinterpret_cast<void*>(1));
  ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
  // ServerReflectionRequest{list_services: ""}: field 7, length-delimited, empty.
  const char request[] = {0x3a, 0x00};
  grpc::Slice slice(request, sizeof(request));
  grpc::ByteBuffer buffer(&slice, 1);
  call->Write(buffer, reinterpret_cast<void*>(2));
  ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
  grpc::ByteBuffer response;
  call->Read(&response, reinterpret_cast<void*>(3));
  ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
  const auto text_of = [](grpc::ByteBuffer& buffer) {
    std::vector<grpc::Slice> slices;
    EXPECT_TRUE(buffer.Dump(&slices).ok());
    std::string text;
    for (const auto& s : slices) text.append(reinterpret_cast<const char*>(s.begin()), s.size());
    return text;
  };
  const std::string listed = text_of(response);
  EXPECT_NE(listed.find("articulate3d.v1.Articulate3D"), std::string::npos);
  EXPECT_NE(listed.find("grpc.health.v1.Health"), std::string::npos);
  // Every listed service can be described (what grpcurl/grpcui do next): the file that defines
  // it comes back, not an error_response (field 7) "Symbol not found".
  for (const std::string symbol : {"articulate3d.v1.Articulate3D", "grpc.health.v1.Health"}) {
    // ServerReflectionRequest{file_containing_symbol: symbol}: field 4, length-delimited.
    std::string request_bytes = {0x22, static_cast<char>(symbol.size())};
    request_bytes += symbol;
    grpc::Slice request_slice(request_bytes.data(), request_bytes.size());
    grpc::ByteBuffer request_buffer(&request_slice, 1);
    call->Write(request_buffer, reinterpret_cast<void*>(5));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    grpc::ByteBuffer described;
    call->Read(&described, reinterpret_cast<void*>(6));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    const std::string text = text_of(described);
    EXPECT_EQ(text.find("not found"), std::string::npos) << symbol;
    const std::string file = symbol == "grpc.health.v1.Health" ? "grpc/health/v1/health.proto"
                                                               : "articulate3d/v1/articulate3d.proto";
    EXPECT_NE(text.find(file), std::string::npos) << symbol;
  }
  context.TryCancel();
  grpc::Status finish_status;
  call->Finish(&finish_status, reinterpret_cast<void*>(4));
  cq.Next(&tag, &ok);
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {}
}

pb::RenderRequest render_request(const std::string& asset_path, int views, int size) {
  pb::RenderRequest r;
  const std::vector<unsigned char> file = read_file(shared_path(asset_path));
  r.mutable_asset()->set_data(std::string(file.begin(), file.end()));
  r.mutable_asset()->set_filename("Fox.glb");
  r.mutable_views()->set_views(views);
  r.mutable_views()->set_size(size);
  r.set_surface(true);
  r.set_depth(true);
  return r;
}

StreamOutcome run_render(pb::Articulate3D::Stub& stub, const pb::RenderRequest& request) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto reader = stub.Render(&context, request);
  return drain_stream(context, reader);
}

TEST_F(ServerTest, RenderStreamsEachViewWithItsBuffers) {
  auto server = start();
  auto stub = server->stub();
  StreamOutcome out = run_render(*stub, render_request("assets/khronos/Fox.glb", 2, 64));
  ASSERT_TRUE(out.status.ok()) << out.status.error_message() << server->log();
  expect_gap_free(out.events, 1);
  std::vector<pb::RenderedView> views;
  for (const auto& e : out.events)
    if (e.has_view()) views.push_back(e.view());
  ASSERT_EQ(views.size(), 2u);
  for (size_t v = 0; v < views.size(); ++v) {
    const pb::RenderedView& view = views[v];
    EXPECT_EQ(view.index(), static_cast<int>(v));
    ASSERT_EQ(view.color().width(), 64);
    ASSERT_EQ(view.color().channels(), 4);
    ASSERT_EQ(view.color().data().size(), 64u * 64 * 4);
    ASSERT_EQ(view.mask().data().size(), 64u * 64);
    ASSERT_EQ(view.triangle_id().data().size(), 64u * 64 * 4);
    ASSERT_EQ(view.barycentrics().data().size(), 64u * 64 * 8);
    ASSERT_EQ(view.depth().data().size(), 64u * 64 * 4);
    EXPECT_EQ(view.world_to_camera().m_size(), 16);
    // Every foreground pixel of the mask has a triangle, every background pixel has none.
    const auto* mask = reinterpret_cast<const uint8_t*>(view.mask().data().data());
    const auto* tri = reinterpret_cast<const uint32_t*>(view.triangle_id().data().data());
    int foreground = 0;
    for (int i = 0; i < 64 * 64; ++i) {
      foreground += mask[i] != 0;
      ASSERT_EQ(mask[i] != 0, tri[i] != 0xFFFFFFFFu) << "pixel " << i;
      if (tri[i] != 0xFFFFFFFFu) ASSERT_LT(tri[i], 576u);  // Fox.glb has 576 triangles
    }
    EXPECT_GT(foreground, 64 * 64 / 50);
  }
  ASSERT_EQ(out.events.back().state().state(), pb::JOB_STATE_SUCCEEDED);

  // An upload referenced by sha256 renders the same.
  pb::RenderRequest by_digest = render_request("assets/khronos/Fox.glb", 1, 32);
  by_digest.mutable_asset()->set_sha256(a3d::sha256_hex(by_digest.asset().data()));
  StreamOutcome again = run_render(*stub, by_digest);
  ASSERT_TRUE(again.status.ok()) << again.status.error_message();

  // Bad inputs name the problem.
  pb::RenderRequest too_many = render_request("assets/khronos/Fox.glb", 17, 32);
  StreamOutcome refused = run_render(*stub, too_many);
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(refused.status.error_message().find("views"), std::string::npos);
  pb::RenderRequest broken = render_request("assets/khronos/Fox.glb", 1, 32);
  broken.mutable_asset()->set_data(broken.asset().data().substr(0, 2000));  // truncated GLB
  StreamOutcome bad = run_render(*stub, broken);
  EXPECT_EQ(bad.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad.status.error_message();
  pb::RenderRequest unknown = render_request("assets/khronos/Fox.glb", 1, 32);
  unknown.mutable_asset()->set_sha256(std::string(64, 'e'));
  EXPECT_EQ(run_render(*stub, unknown).status.error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServerTest, SolvePoseFromRenderedSurfacePointsKeepsTheRestPose) {
  auto server = start();
  auto stub = server->stub();
  // Correspondences taken from a render of the rest pose: each target is the pixel where its
  // surface point already is, so the solve must end near zero error and the rotations are the
  // asset's own rest rotations for all 24 joints.
  StreamOutcome rendered = run_render(*stub, render_request("assets/khronos/Fox.glb", 2, 64));
  ASSERT_TRUE(rendered.status.ok()) << rendered.status.error_message();
  pb::SolvePoseRequest solve;
  *solve.mutable_asset() = render_request("assets/khronos/Fox.glb", 2, 64).asset();
  solve.mutable_views()->set_views(2);
  solve.mutable_views()->set_size(64);
  solve.set_max_iterations(20);
  for (const auto& e : rendered.events) {
    if (!e.has_view()) continue;
    pb::ViewCorrespondences* v = solve.add_correspondences();
    add_surface_matches(e.view(), 7, v);
    ASSERT_GT(v->matches_size(), 10);
  }
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto reader = stub->SolvePose(&context, solve);
  StreamOutcome out = drain_stream(context, reader);
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  const pb::JobEvent& last = out.events.back();
  ASSERT_TRUE(last.has_result());
  const pb::SolvePoseResult& result = last.result().solve();
  EXPECT_EQ(result.rotations_size(), 24);
  EXPECT_LT(result.metrics().at("after_mean_px"), 1.0);

  pb::SolvePoseRequest bad = solve;
  bad.mutable_correspondences(0)->set_view(5);
  grpc::ClientContext bad_context;
  auto bad_reader = stub->SolvePose(&bad_context, bad);
  StreamOutcome refused = drain_stream(bad_context, bad_reader);
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(refused.status.error_message().find("correspondences[0].view 5"), std::string::npos)
      << refused.status.error_message();
}

TEST(ServerStartup, BadConfigurationExitsWithAClearMessage) {
  const std::string dir = temp_dir("a3d-badconfig");
  const std::string command = server_binary() + " --heavy-slots -3 2>" + dir + "/err";
  const int rc = std::system(command.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
  EXPECT_NE(slurp(dir + "/err").find("heavy_slots: -3"), std::string::npos) << slurp(dir + "/err");
  const int rc2 = std::system((server_binary() + " --no-such-flag 1 2>" + dir + "/err").c_str());
  EXPECT_EQ(WEXITSTATUS(rc2), 2);
  EXPECT_NE(slurp(dir + "/err").find("--no-such-flag"), std::string::npos);
}

}  // namespace
}  // namespace a3d::test
