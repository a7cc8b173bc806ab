// articulate3d: the command-line client of articulate3d-server. Every RPC is a subcommand;
// streamed jobs show a live progress bar with ETA (or NDJSON events with --json), a broken stream
// is resumed from the last event seen, and the exit code tells scripts what happened (see
// exit_codes.h and --help).
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <thread>

#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>

#include "articulate3d/v1/articulate3d.grpc.pb.h"
#include "articulate3d/v1/job_state.h"
#include "core/error.h"
#include "exit_codes.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "outputs.h"
#include "tools/args.h"
#include "tools/progress_bar.h"

namespace a3d::client {
namespace {

namespace pb = articulate3d::v1;
using tools::Args;
using tools::ProgressBar;

constexpr int kMaxMessageBytes = 256 << 20;  // the client accepts whatever the server may send
constexpr int kUploadChunkBytes = 1 << 20;

const std::set<std::string> kFlags = {"json", "depth", "surface", "detach", "heavy", "fail"};
const std::set<std::string> kConnectionOptions = {"server", "token", "tls-ca", "tls-cert", "tls-key",
                                                  "tls-name", "json", "timeout"};
const std::set<std::string> kJobOptions = {"job-id", "priority", "job-timeout", "detach", "out",
                                           "request", "resume-retries"};

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) invalid_argument("cannot read '{}'", path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

std::string to_json(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, options);
  return out;
}

struct Connection {
  std::string address;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<pb::Articulate3D::Stub> stub;
  std::string token;
  double timeout_s = 0;
  bool json = false;

  // Whether the channel is connected now (a server whose stage is not serving also answers
  // UNAVAILABLE, over a working connection).
  bool channel_reached() const { return channel->GetState(false) == GRPC_CHANNEL_READY; }

  void prepare(grpc::ClientContext& context) const {
    if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
    if (timeout_s > 0)
      context.set_deadline(std::chrono::system_clock::now() +
                           std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000)));
  }
};

std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? v : fallback;
}

Connection connect(const Args& args) {
  Connection c;
  const std::string server = args.get("server", env_or("A3D_SERVER", "127.0.0.1:50051"));
  c.address = server;
  c.token = args.get("token", env_or("A3D_TOKEN", ""));
  c.timeout_s = args.get_double("timeout", 0);
  c.json = args.has("json");
  grpc::ChannelArguments channel_args;
  channel_args.SetMaxReceiveMessageSize(kMaxMessageBytes);
  channel_args.SetMaxSendMessageSize(kMaxMessageBytes);
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials();
  if (args.has("tls-ca") || args.has("tls-cert")) {
    grpc::SslCredentialsOptions tls;
    if (args.has("tls-ca")) tls.pem_root_certs = read_file(args.get("tls-ca", ""));
    if (args.has("tls-cert")) {
      tls.pem_cert_chain = read_file(args.get("tls-cert", ""));
      tls.pem_private_key = read_file(args.require("tls-key"));
    }
    credentials = grpc::SslCredentials(tls);
    if (args.has("tls-name")) channel_args.SetSslTargetNameOverride(args.get("tls-name", ""));
  }
  c.channel = grpc::CreateCustomChannel(server, credentials, channel_args);
  c.stub = pb::Articulate3D::NewStub(c.channel);
  return c;
}

int report(const grpc::Status& status, const char* what) {
  if (!status.ok())
    std::fprintf(stderr, "articulate3d %s: %s (%s)\n", what, status.error_message().c_str(),
                 [&] {
                   static const char* kNames[] = {"OK", "CANCELLED", "UNKNOWN", "INVALID_ARGUMENT",
                                                  "DEADLINE_EXCEEDED", "NOT_FOUND", "ALREADY_EXISTS",
                                                  "PERMISSION_DENIED", "RESOURCE_EXHAUSTED",
                                                  "FAILED_PRECONDITION", "ABORTED", "OUT_OF_RANGE",
                                                  "UNIMPLEMENTED", "INTERNAL", "UNAVAILABLE",
                                                  "DATA_LOSS", "UNAUTHENTICATED"};
                   const int code = status.error_code();
                   return code >= 0 && code <= 16 ? kNames[code] : "?";
                 }());
  return exit_code(status);
}

// ---------------------------------------------------------------------------------------------
// Streams

struct Watched {
  std::string job_id;
  int64_t last_sequence = 0;
  pb::JobResult result;
  bool has_result = false;
  int64_t result_bytes = 0;
  pb::JobState state = pb::JOB_STATE_UNSPECIFIED;
  std::vector<pb::RenderedView> views;
  bool heard = false;  // any event came: the server was reached at least once
  std::vector<pb::Progress> previews;  // progress events that carry a preview image
};

// Shows one event (progress bar or NDJSON) and records what the caller needs.
void show(const pb::JobEvent& e, const Connection& c, ProgressBar& bar, Watched& w) {
  w.heard = true;
  w.job_id = e.job_id();
  w.last_sequence = e.sequence();
  if (e.has_view()) w.views.push_back(e.view());
  if (e.has_state()) {
    w.state = e.state().state();
    w.result_bytes = e.result_bytes();
    if (e.has_result()) {
      w.result = e.result();
      w.has_result = true;
    }
  }
  if (c.json) {
    pb::JobEvent copy = e;
    copy.clear_result();  // results go to --out files, not into the event lines
    if (copy.has_view()) {
      for (pb::Image* image : {copy.mutable_view()->mutable_color(), copy.mutable_view()->mutable_mask(),
                               copy.mutable_view()->mutable_depth(), copy.mutable_view()->mutable_triangle_id(),
                               copy.mutable_view()->mutable_barycentrics()})
        image->clear_data();
    }
    std::printf("%s\n", to_json(copy).c_str());
    std::fflush(stdout);
    return;
  }
  if (e.has_progress() && e.progress().has_preview()) w.previews.push_back(e.progress());
  if (e.has_progress()) {
    const pb::Progress& p = e.progress();
    bar.update(p.phase().empty() ? p.stage() : p.stage() + "/" + p.phase(), p.step(), p.total(),
               p.elapsed_s(), p.eta_s());
  } else if (e.has_state()) {
    std::string line = fmt::format("job {}: {}", e.job_id(), pb::job_state_word(e.state().state()));
    if (!e.state().error().message().empty()) line += ": " + e.state().error().message();
    bar.note(line);
  } else if (e.has_view()) {
    bar.note(fmt::format("view {} ({}x{})", e.view().index(), e.view().color().width(),
                         e.view().color().height()));
  }
}

// Reads a job stream to its end; when the connection breaks after the job id is known, resumes
// with WatchJob from the last event seen (up to `retries` times).
template <typename Start>
grpc::Status follow(const Connection& c, Start&& start, int retries, Watched& w) {
  ProgressBar bar;
  grpc::Status status;
  {
    grpc::ClientContext context;
    c.prepare(context);
    auto reader = start(context);
    pb::JobEvent event;
    while (reader->Read(&event)) show(event, c, bar, w);
    status = reader->Finish();
  }
  // Nothing heard: the server is down, elsewhere, or said no (a stage not serving). One clear
  // message and no resume attempts; resuming is for a connection lost in the middle of a job.
  if (status.error_code() == grpc::StatusCode::UNAVAILABLE && !w.heard) {
    bar.finish();
    if (!c.channel_reached())
      return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                          fmt::format("cannot connect to the server at {}: {}", c.address, status.error_message()));
    return status;
  }
  for (int attempt = 1; status.error_code() == grpc::StatusCode::UNAVAILABLE && !w.job_id.empty() &&
                        w.state != pb::JOB_STATE_INTERRUPTED && attempt <= retries;
       ++attempt) {
    bar.note(fmt::format("connection lost; resuming job {} after event {} (attempt {}/{})", w.job_id,
                         w.last_sequence, attempt, retries));
    std::this_thread::sleep_for(std::chrono::milliseconds(500 * attempt));
    grpc::ClientContext context;
    c.prepare(context);
    pb::WatchJobRequest watch;
    watch.set_job_id(w.job_id);
    watch.set_after_sequence(w.last_sequence);
    auto reader = c.stub->WatchJob(&context, watch);
    pb::JobEvent event;
    while (reader->Read(&event)) show(event, c, bar, w);
    status = reader->Finish();
  }
  bar.finish();
  return status;
}

grpc::Status fetch_result(const Connection& c, const std::string& id, std::string* bytes) {
  grpc::ClientContext context;
  c.prepare(context);
  pb::GetResultRequest request;
  request.set_job_id(id);
  auto reader = c.stub->GetResult(&context, request);
  pb::ResultChunk chunk;
  bytes->clear();
  while (reader->Read(&chunk)) {
    if (chunk.offset() != static_cast<int64_t>(bytes->size()))
      return grpc::Status(grpc::StatusCode::DATA_LOSS, "result chunks out of order");
    *bytes += chunk.data();
  }
  return reader->Finish();
}

// `explain`: the job chose a keypoint method (articulate, keypoints); its result is fetched even
// without --out so that the choice and its reason are printed.
int finish_job(const Connection& c, const grpc::Status& status, const Watched& w, const Args& args,
               bool explain = false) {
  if (!status.ok()) return report(status, "job");
  const std::string out = args.get("out", "");
  pb::JobResult result = w.result;
  if (!w.has_result && (!out.empty() || (explain && !c.json))) {
    std::string bytes;
    grpc::Status s = fetch_result(c, w.job_id, &bytes);
    if (!s.ok()) return report(s, "result");
    if (!result.ParseFromString(bytes))
      return report(grpc::Status(grpc::StatusCode::DATA_LOSS, "the result does not parse"), "result");
  }
  // Which keypoint method ran and why (auto may pass over a model's features), in the output.
  const auto say_method = [&](const std::string& method, const std::string& reason) {
    if (!c.json && !method.empty()) std::fprintf(stderr, "keypoints: %s (%s)\n", method.c_str(), reason.c_str());
  };
  if (result.has_articulate()) say_method(result.articulate().keypoint_method(), result.articulate().keypoint_reason());
  if (result.has_keypoints()) say_method(result.keypoints().method(), result.keypoints().reason());
  const std::vector<std::string> files = save_outputs(result, w.previews, out);
  if (!c.json && !files.empty()) std::fprintf(stderr, "wrote %zu files under %s\n", files.size(), out.c_str());
  if (!c.json) std::fprintf(stderr, "job %s succeeded%s\n", w.job_id.c_str(), out.empty() ? "" : (" → " + out).c_str());
  return kOk;
}

// ---------------------------------------------------------------------------------------------
// Building requests

template <typename Request>
Request base_request(const Args& args) {
  Request r;
  if (args.has("request")) {
    const auto s = google::protobuf::util::JsonStringToMessage(read_file(args.get("request", "")), &r);
    if (!s.ok()) invalid_argument("--request: {}", s.ToString());
  }
  pb::JobOptions* o = r.mutable_options();
  if (args.has("job-id")) o->set_job_id(args.get("job-id", ""));
  if (args.has("priority")) o->set_priority(args.get_int("priority", 0));
  if (args.has("job-timeout")) o->set_timeout_s(args.get_double("job-timeout", 0));
  if (args.has("detach")) o->set_keep_running_on_disconnect(true);
  return r;
}

void set_asset(const Args& args, pb::AssetInput* asset) {
  if (args.has("asset")) {
    const std::string path = args.get("asset", "");
    asset->set_data(read_file(path));
    asset->set_filename(std::filesystem::path(path).filename().string());
  } else if (args.has("asset-sha")) {
    asset->set_sha256(args.get("asset-sha", ""));
  }
}

void set_views(const Args& args, pb::ViewSet* views) {
  if (args.has("views")) views->set_views(args.get_int("views", 0));
  if (args.has("size")) views->set_size(args.get_int("size", 0));
}

std::set<std::string> known(std::initializer_list<std::string> extra, bool job = true) {
  std::set<std::string> k = kConnectionOptions;
  if (job) k.insert(kJobOptions.begin(), kJobOptions.end());
  k.insert(extra.begin(), extra.end());
  return k;
}

// ---------------------------------------------------------------------------------------------
// Commands

int cmd_info(const Args& args) {
  args.allow_only(known({}, false));
  Connection c = connect(args);
  grpc::ClientContext context;
  c.prepare(context);
  pb::ServerInfo info;
  grpc::Status s = c.stub->GetServerInfo(&context, {}, &info);
  if (!s.ok()) return report(s, "info");
  if (c.json) {
    std::printf("%s\n", to_json(info).c_str());
    return kOk;
  }
  std::printf("articulate3d-server %s (%s)%s%s\n", info.version().c_str(), info.api_version().c_str(),
              info.tls() ? ", TLS" : "", info.draining() ? ", DRAINING" : "");
  std::printf("workers: %d heavy slot(s) x %d threads, %d light; queue %d/%d\n", info.heavy_slots(),
              info.intra_op_threads(), info.light_workers(), info.queue_depth(), info.limits().max_queue());
  for (const pb::StageInfo& st : info.stages())
    std::printf("  %-11s %-12s %s\n", st.name().c_str(), st.serving() ? "SERVING" : "NOT_SERVING",
                st.detail().c_str());
  for (const pb::ModelInfo& m : info.models()) std::printf("model %s: %s\n", m.name().c_str(), m.path().c_str());
  return kOk;
}

int cmd_health(const Args& args) {
  args.allow_only(known({"service"}, false));
  Connection c = connect(args);
  auto health = grpc::health::v1::Health::NewStub(c.channel);
  grpc::ClientContext context;
  c.prepare(context);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(args.get("service", ""));
  grpc::health::v1::HealthCheckResponse response;
  grpc::Status s = health->Check(&context, request, &response);
  if (!s.ok()) return report(s, "health");
  const bool serving = response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
  std::printf("%s\n", serving ? "SERVING" : "NOT_SERVING");
  return serving ? kOk : kUnavailable;
}

int cmd_upload(const Args& args) {
  args.allow_only(known({}, false));
  if (args.positional().size() != 1) invalid_argument("usage: articulate3d upload FILE");
  Connection c = connect(args);
  const std::string bytes = read_file(args.positional()[0]);
  grpc::ClientContext context;
  c.prepare(context);
  pb::AssetRef ref;
  auto writer = c.stub->UploadAsset(&context, &ref);
  for (size_t offset = 0; offset < bytes.size() || offset == 0; offset += kUploadChunkBytes) {
    pb::UploadAssetChunk chunk;
    if (offset == 0) {
      chunk.set_total_bytes(static_cast<int64_t>(bytes.size()));
      chunk.set_filename(std::filesystem::path(args.positional()[0]).filename().string());
    }
    chunk.set_data(bytes.substr(offset, kUploadChunkBytes));
    if (!writer->Write(chunk)) break;
    if (bytes.empty()) break;
  }
  writer->WritesDone();
  grpc::Status s = writer->Finish();
  if (!s.ok()) return report(s, "upload");
  if (c.json) std::printf("%s\n", to_json(ref).c_str());
  else std::printf("%s\n", ref.sha256().c_str());
  return kOk;
}

template <typename Request, typename Call>
int run_stage(const Args& args, Request request, Call call, bool explain = false) {
  Connection c = connect(args);
  Watched w;
  const grpc::Status s = follow(
      c, [&](grpc::ClientContext& context) { return call(*c.stub, context, request); },
      args.get_int("resume-retries", 3), w);
  return finish_job(c, s, w, args, explain);
}

int cmd_render(const Args& args) {
  args.allow_only(known({"asset", "asset-sha", "views", "size", "depth", "surface"}));
  auto r = base_request<pb::RenderRequest>(args);
  set_asset(args, r.mutable_asset());
  set_views(args, r.mutable_views());
  if (args.has("depth")) r.set_depth(true);
  if (args.has("surface")) r.set_surface(true);
  return run_stage(args, r, [](auto& stub, auto& ctx, const auto& req) { return stub.Render(&ctx, req); });
}

int cmd_generate(const Args& args) {
  args.allow_only(known({"asset", "asset-sha", "views", "size", "source-prompt", "prompt", "steps",
                         "guidance", "seed", "preview-every"}));
  auto r = base_request<pb::GenerateRequest>(args);
  set_asset(args, r.mutable_asset());
  set_views(args, r.mutable_views());
  if (args.has("source-prompt")) r.set_source_prompt(args.get("source-prompt", ""));
  if (args.has("prompt")) r.set_target_prompt(args.get("prompt", ""));
  if (args.has("steps")) r.set_steps(args.get_int("steps", 0));
  if (args.has("guidance")) r.set_guidance_scale(static_cast<float>(args.get_double("guidance", 0)));
  if (args.has("seed")) r.set_seed(args.get_int("seed", 0));
  if (args.has("preview-every")) r.set_preview_every(args.get_int("preview-every", 0));
  return run_stage(args, r, [](auto& stub, auto& ctx, const auto& req) { return stub.Generate(&ctx, req); });
}

int cmd_keypoints(const Args& args) {
  args.allow_only(known({"asset", "asset-sha", "views", "size", "image", "method", "category"}));
  auto r = base_request<pb::DetectKeypointsRequest>(args);
  set_asset(args, r.mutable_asset());
  set_views(args, r.mutable_views());
  if (args.has("category")) r.set_category(args.get("category", ""));
  for (const std::string& path : args.get_all("image")) {
    pb::Image* image = r.add_images();
    image->set_format(pb::Image::FORMAT_PNG);
    image->set_data(read_file(path));
  }
  if (args.has("method")) r.set_method(args.get("method", ""));
  return run_stage(args, r, [](auto& stub, auto& ctx, const auto& req) { return stub.DetectKeypoints(&ctx, req); },
                   /*explain=*/true);
}

int cmd_solve(const Args& args) {
  args.allow_only(known({"asset", "asset-sha", "views", "size", "max-iterations"}));
  auto r = base_request<pb::SolvePoseRequest>(args);  // correspondences come with --request
  set_asset(args, r.mutable_asset());
  set_views(args, r.mutable_views());
  if (args.has("max-iterations")) r.set_max_iterations(args.get_int("max-iterations", 0));
  return run_stage(args, r, [](auto& stub, auto& ctx, const auto& req) { return stub.SolvePose(&ctx, req); });
}

int cmd_articulate(const Args& args) {
  args.allow_only(known({"asset", "asset-sha", "views", "size", "prompt", "source-prompt", "steps",
                         "guidance", "seed", "preview-every", "target-image", "target-clip",
                         "target-time", "method", "more-prompt"}));
  auto r = base_request<pb::ArticulateRequest>(args);
  for (const std::string& path : args.get_all("target-image")) {
    pb::Image* image = r.add_target_images();
    image->set_format(pb::Image::FORMAT_PNG);
    image->set_data(read_file(path));
  }
  if (args.has("target-clip")) r.set_target_clip(args.get("target-clip", ""));
  if (args.has("target-time")) r.set_target_time(static_cast<float>(args.get_double("target-time", 0)));
  if (args.has("method")) r.set_keypoint_method(args.get("method", ""));
  for (const std::string& prompt : args.get_all("more-prompt")) r.add_more_prompts(prompt);
  set_asset(args, r.mutable_asset());
  set_views(args, r.mutable_views());
  if (args.has("prompt")) r.set_prompt(args.get("prompt", ""));
  if (args.has("source-prompt")) r.set_source_prompt(args.get("source-prompt", ""));
  if (args.has("steps")) r.set_steps(args.get_int("steps", 0));
  if (args.has("guidance")) r.set_guidance_scale(static_cast<float>(args.get_double("guidance", 0)));
  if (args.has("seed")) r.set_seed(args.get_int("seed", 0));
  if (args.has("preview-every")) r.set_preview_every(args.get_int("preview-every", 0));
  return run_stage(args, r, [](auto& stub, auto& ctx, const auto& req) { return stub.Articulate(&ctx, req); },
                   /*explain=*/true);
}

int cmd_diagnose(const Args& args) {
  args.allow_only(known({"steps", "step-ms", "heavy", "fail", "payload-bytes"}));
  auto r = base_request<pb::DiagnosticRequest>(args);
  r.set_steps(args.get_int("steps", 10));
  r.set_step_ms(args.get_int("step-ms", 100));
  r.set_heavy(args.has("heavy"));
  r.set_fail_at_end(args.has("fail"));
  r.set_payload_bytes(args.get_int("payload-bytes", 0));
  return run_stage(args, r, [](auto& stub, auto& ctx, const auto& req) { return stub.RunDiagnostic(&ctx, req); });
}

int print_job(const Connection& c, const pb::Job& job) {
  if (c.json) {
    std::printf("%s\n", to_json(job).c_str());
  } else {
    std::printf("%s  %-11s %-10s events %-5lld%s\n", job.id().c_str(),
                pb::JobKind_Name(job.kind()).substr(9).c_str(), pb::job_state_word(job.state()),
                static_cast<long long>(job.last_sequence()),
                job.error().message().empty() ? "" : ("  " + job.error().message()).c_str());
  }
  return kOk;
}

int cmd_job(const Args& args) {
  const auto& pos = args.positional();
  if (pos.empty()) {
    // `job --help`: the options of every verb.
    args.allow_only(known({"after", "out", "resume-retries", "state", "limit"}, false));
    invalid_argument("usage: articulate3d job get|watch|cancel|list|result ...");
  }
  const std::string verb = pos[0];
  Connection c = connect(args);
  auto need_id = [&]() -> std::string {
    if (pos.size() != 2) invalid_argument("usage: articulate3d job {} JOB_ID", verb);
    return pos[1];
  };
  if (verb == "get" || verb == "cancel") {
    args.allow_only(known({}, false));
    const std::string id = need_id();
    grpc::ClientContext context;
    c.prepare(context);
    pb::Job job;
    grpc::Status s;
    if (verb == "get") {
      pb::GetJobRequest r;
      r.set_job_id(id);
      s = c.stub->GetJob(&context, r, &job);
    } else {
      pb::CancelJobRequest r;
      r.set_job_id(id);
      s = c.stub->CancelJob(&context, r, &job);
    }
    if (!s.ok()) return report(s, verb.c_str());
    return print_job(c, job);
  }
  if (verb == "watch") {
    args.allow_only(known({"after", "out", "resume-retries"}, false));
    const std::string id = need_id();
    Watched w;
    w.job_id = id;
    pb::WatchJobRequest r;
    r.set_job_id(id);
    r.set_after_sequence(args.get_int("after", 0));
    const grpc::Status s = follow(
        c, [&](grpc::ClientContext& context) { return c.stub->WatchJob(&context, r); },
        args.get_int("resume-retries", 3), w);
    return finish_job(c, s, w, args);
  }
  if (verb == "list") {
    args.allow_only(known({"state", "limit"}, false));
    pb::ListJobsRequest r;
    for (const std::string& name : args.get_all("state")) {
      pb::JobState state;
      std::string upper = "JOB_STATE_";
      for (char ch : name) upper += static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
      if (!pb::JobState_Parse(upper, &state)) invalid_argument("--state '{}' is not a job state", name);
      r.add_states(state);
    }
    r.set_limit(args.get_int("limit", 0));
    grpc::ClientContext context;
    c.prepare(context);
    pb::ListJobsResponse response;
    grpc::Status s = c.stub->ListJobs(&context, r, &response);
    if (!s.ok()) return report(s, "list");
    for (const pb::Job& job : response.jobs()) print_job(c, job);
    return kOk;
  }
  if (verb == "result") {
    args.allow_only(known({"out"}, false));
    const std::string id = need_id();
    std::string bytes;
    grpc::Status s = fetch_result(c, id, &bytes);
    if (!s.ok()) return report(s, "result");
    pb::JobResult result;
    if (!result.ParseFromString(bytes))
      return report(grpc::Status(grpc::StatusCode::DATA_LOSS, "the result does not parse"), "result");
    if (args.has("out")) save_outputs(result, {}, args.get("out", ""));
    else if (c.json) std::printf("%s\n", to_json(result).c_str());
    else std::printf("%zu result bytes (use --out DIR to save them)\n", bytes.size());
    return kOk;
  }
  invalid_argument("unknown job command '{}' (get, watch, cancel, list, result)", verb);
}

struct Command {
  const char* name;
  const char* summary;
  std::function<int(const Args&)> run;
};

const std::vector<Command>& commands() {
  static const std::vector<Command> kCommands = {
      {"info", "server version, stages, models, limits", cmd_info},
      {"health", "grpc.health.v1 check [--service NAME]", cmd_health},
      {"upload", "upload FILE once, print its sha256 (use with --asset-sha)", cmd_upload},
      {"render", "render views of --asset FILE [--views N --size S --depth --surface]", cmd_render},
      {"generate", "target views for --asset and --prompt (diffusion)", cmd_generate},
      {"keypoints", "correspondences: --asset FILE --image TARGET.png per view [--method M]", cmd_keypoints},
      {"solve", "pose solve from --request FILE.json correspondences", cmd_solve},
      {"articulate", "the whole pipeline: --asset FILE (--prompt TEXT | --target-image PNG... | --target-clip NAME) --out posed.glb", cmd_articulate},
      {"diagnose", "a synthetic job [--steps N --step-ms MS --heavy] (if the server enables it)", cmd_diagnose},
      {"job", "get|watch|cancel|result JOB_ID, list [--state S]", cmd_job},
  };
  return kCommands;
}

void usage() {
  std::fprintf(stderr,
               "usage: articulate3d COMMAND [options]\n\ncommands:\n");
  for (const Command& c : commands()) std::fprintf(stderr, "  %-11s %s\n", c.name, c.summary);
  std::fprintf(stderr,
               "\nconnection: --server HOST:PORT (A3D_SERVER, default 127.0.0.1:50051) --token T (A3D_TOKEN)\n"
               "            --tls-ca PEM [--tls-cert PEM --tls-key PEM] [--tls-name NAME] --timeout SECONDS --json\n"
               "jobs:       --job-id ID (re-attach) --priority N --job-timeout S --detach --out DIR|FILE.glb\n"
               "            --request FILE.json (the request as protobuf JSON) --resume-retries N\n"
               "exit codes: 0 ok, 1 failed, 2 invalid argument, 3 not found, 4 unavailable/interrupted\n"
               "            (server unreachable, stage not serving, job interrupted),\n"
               "            5 out of capacity: queue full, disk full or data quota (retry later),\n"
               "            6 deadline exceeded, 7 cancelled, 8 auth, 9 precondition\n");
}

}  // namespace
}  // namespace a3d::client

int main(int argc, char** argv) {
  using namespace a3d::client;
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    usage();
    return argc < 2 ? kUsage : kOk;
  }
  const std::string name = argv[1];
  for (const Command& c : commands()) {
    if (name != c.name) continue;
    try {
      a3d::tools::Args args(std::vector<std::string>(argv + 2, argv + argc), kFlags);
      return c.run(args);
    } catch (const a3d::tools::HelpRequested& help) {
      std::fputs(a3d::tools::help_text(std::string("articulate3d ") + c.name + " [options]", c.summary, help).c_str(),
                 stdout);
      return kOk;
    } catch (const a3d::Error& e) {
      std::fprintf(stderr, "articulate3d %s: %s\n", c.name, e.what());
      return e.code() == a3d::ErrorCode::kInvalidArgument ? kUsage : kFailed;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "articulate3d %s: internal error: %s\n", c.name, e.what());
      return kFailed;
    }
  }
  std::fprintf(stderr, "articulate3d: unknown command '%s'\n", name.c_str());
  usage();
  return kUsage;
}
