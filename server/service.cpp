#include "server/service.h"

#include <chrono>
#include <fstream>
#include <type_traits>

#include <spdlog/spdlog.h>

#include "articulate3d/v1/job_state.h"
#include "server/error_map.h"

#ifndef A3D_VERSION
#define A3D_VERSION "0.0.0"
#endif

namespace a3d::server {
namespace {

constexpr auto kPollInterval = std::chrono::milliseconds(100);

std::string metadata(const grpc::ServerContext* context, const char* key) {
  const auto& md = context->client_metadata();
  auto it = md.find(key);
  return it == md.end() ? std::string() : std::string(it->second.data(), it->second.size());
}

grpc::Status job_outcome(const pb::Job& job) {
  switch (job.state()) {
    case pb::JOB_STATE_SUCCEEDED: return grpc::Status::OK;
    case pb::JOB_STATE_CANCELLED:
      return grpc::Status(grpc::StatusCode::CANCELLED,
                          fmt::format("job {} was cancelled: {}", job.id(), job.error().message()));
    case pb::JOB_STATE_INTERRUPTED:
      return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                          fmt::format("job {} was interrupted: {}", job.id(), job.error().message()));
    default: {
      grpc::Status status = to_grpc_status(job.error());
      return grpc::Status(status.error_code(),
                          fmt::format("job {} failed: {}", job.id(), status.error_message()));
    }
  }
}

}  // namespace

Articulate3DService::Articulate3DService(const ServerConfig& config, JobManager& jobs,
                                         AssetStore& assets, const StageRegistry& stages,
                                         const Authorizer& auth, Metrics& metrics)
    : config_(config), jobs_(jobs), assets_(assets), stages_(stages), auth_(auth),
      metrics_(metrics) {
  metrics_.describe("a3d_rpc_total", Metrics::Type::kCounter, "RPCs by method and status code");
  metrics_.describe("a3d_rpc_seconds", Metrics::Type::kHistogram, "RPC handling time by method");
}

// Every handler runs through here: authorisation, the one error mapping, metrics.
template <typename Body>
grpc::Status Articulate3DService::guarded(grpc::ServerContext* context, const char* method,
                                          Scope scope, Body&& body) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status status;
  const AuthDecision decision = auth_.check(metadata(context, "authorization"), scope);
  if (decision.outcome == AuthDecision::Outcome::kUnauthenticated) {
    status = grpc::Status(grpc::StatusCode::UNAUTHENTICATED, decision.message);
  } else if (decision.outcome == AuthDecision::Outcome::kPermissionDenied) {
    status = grpc::Status(grpc::StatusCode::PERMISSION_DENIED, decision.message);
  } else {
    try {
      if constexpr (std::is_invocable_v<Body, const Caller&>) status = body(decision.caller);
      else status = body();
    } catch (const Error& e) {
      status = to_grpc_status(e);
      if (e.code() == ErrorCode::kResourceExhausted)
        context->AddTrailingMetadata("a3d-retry-after-s",
                                     fmt::format("{:.0f}", jobs_.retry_after_s()));
    } catch (const std::exception& e) {
      spdlog::error("{}: internal error: {}", method, e.what());
      status = grpc::Status(grpc::StatusCode::INTERNAL, fmt::format("internal error: {}", e.what()));
    }
  }
  metrics_.increment("a3d_rpc_total",
                     {{"method", method}, {"code", std::to_string(status.error_code())}});
  metrics_.observe("a3d_rpc_seconds", {{"method", method}},
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  if (!status.ok() && status.error_code() != grpc::StatusCode::CANCELLED)
    spdlog::debug("{} → {} {}", method, static_cast<int>(status.error_code()), status.error_message());
  return status;
}

void Articulate3DService::canonicalize_asset(pb::AssetInput* asset) {
  if (asset->source_case() != pb::AssetInput::kData) {
    if (!assets_.contains(asset->sha256()))
      not_found("asset sha256 {} is not on this server (upload it with UploadAsset)", asset->sha256());
    return;
  }
  // Inline bytes go to the asset store so that job records stay small and a job re-sent with
  // the same bytes matches its earlier request.
  const std::string digest = assets_.put(asset->data());
  asset->set_sha256(digest);
}

grpc::Status Articulate3DService::stage_call(grpc::ServerContext* context, pb::JobRequest request,
                                             const pb::JobOptions& options, const Caller& caller,
                                             grpc::ServerWriter<pb::JobEvent>* writer) {
  validate_job_options(options, config_);
  const auto kind = static_cast<pb::JobKind>(request.request_case());
  Stage* stage = stages_.find(kind);
  if (!stage || !stage->status().serving) {
    for (const StageDescriptor& d : public_stages())
      if (d.kind == kind)
        fail(ErrorCode::kUnavailable, "stage '{}' is not serving: {}", d.name,
             stage ? stage->status().detail : d.missing_detail);
    fail(ErrorCode::kUnavailable, "unknown stage");
  }
  stage->validate(request);
  switch (request.request_case()) {
    case pb::JobRequest::kRender: canonicalize_asset(request.mutable_render()->mutable_asset()); break;
    case pb::JobRequest::kGenerate: canonicalize_asset(request.mutable_generate()->mutable_asset()); break;
    case pb::JobRequest::kSolve: canonicalize_asset(request.mutable_solve()->mutable_asset()); break;
    case pb::JobRequest::kKeypoints: canonicalize_asset(request.mutable_keypoints()->mutable_asset()); break;
    case pb::JobRequest::kArticulate: canonicalize_asset(request.mutable_articulate()->mutable_asset()); break;
    default: break;
  }
  std::optional<std::chrono::steady_clock::time_point> deadline;
  const bool cancel_on_disconnect = !options.keep_running_on_disconnect();
  if (cancel_on_disconnect && context->deadline() != std::chrono::system_clock::time_point::max()) {
    const auto remaining = context->deadline() - std::chrono::system_clock::now();
    deadline = std::chrono::steady_clock::now() +
               std::chrono::duration_cast<std::chrono::steady_clock::duration>(remaining);
  }
  Submission submission = jobs_.submit(request, options, deadline, caller);
  context->AddInitialMetadata("a3d-job-id", submission.job->id());
  context->AddInitialMetadata("a3d-attached", submission.attached ? "1" : "0");
  return stream_events(context, submission.job, 0, cancel_on_disconnect && !submission.attached,
                       writer);
}

grpc::Status Articulate3DService::stream_events(grpc::ServerContext* context,
                                                const std::shared_ptr<Job>& job,
                                                int64_t after_sequence, bool cancel_on_disconnect,
                                                grpc::ServerWriter<pb::JobEvent>* writer) {
  int64_t sent = after_sequence;
  for (;;) {
    std::vector<pb::JobEvent> batch;
    const bool finished = job->wait_events(sent, &batch, kPollInterval);
    bool write_failed = false;
    for (pb::JobEvent& event : batch) {
      if (event.has_state() && event.state().state() == pb::JOB_STATE_SUCCEEDED &&
          event.result_bytes() <= config_.inline_result_bytes) {
        // Throws (and marks the job FAILED) when the stored result is missing or corrupt.
        event.mutable_result()->ParseFromString(jobs_.result(job->snapshot()));
      }
      if (!writer->Write(event)) {
        write_failed = true;
        break;
      }
      sent = event.sequence();
    }
    if (write_failed || context->IsCancelled()) {
      if (cancel_on_disconnect && !is_terminal(job->snapshot().state())) {
        spdlog::info("job={} the client went away; cancelling", job->id());
        jobs_.cancel(job->id(), Caller{{}, /*admin=*/true});  // the server's own cancel
      }
      return grpc::Status(grpc::StatusCode::CANCELLED, "the call was cancelled");
    }
    if (finished) return job_outcome(job->snapshot());
  }
}

// ---------------------------------------------------------------------------------------------
// Stage RPCs

grpc::Status Articulate3DService::Render(grpc::ServerContext* context, const pb::RenderRequest* request,
                                         grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "Render", Scope::kRun, [&](const Caller& caller) {
    pb::JobRequest job;
    *job.mutable_render() = *request;
    return stage_call(context, std::move(job), request->options(), caller, writer);
  });
}

grpc::Status Articulate3DService::Generate(grpc::ServerContext* context,
                                           const pb::GenerateRequest* request,
                                           grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "Generate", Scope::kRun, [&](const Caller& caller) {
    pb::JobRequest job;
    *job.mutable_generate() = *request;
    return stage_call(context, std::move(job), request->options(), caller, writer);
  });
}

grpc::Status Articulate3DService::DetectKeypoints(grpc::ServerContext* context,
                                                  const pb::DetectKeypointsRequest* request,
                                                  grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "DetectKeypoints", Scope::kRun, [&](const Caller& caller) {
    pb::JobRequest job;
    *job.mutable_keypoints() = *request;
    return stage_call(context, std::move(job), request->options(), caller, writer);
  });
}

grpc::Status Articulate3DService::SolvePose(grpc::ServerContext* context,
                                            const pb::SolvePoseRequest* request,
                                            grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "SolvePose", Scope::kRun, [&](const Caller& caller) {
    pb::JobRequest job;
    *job.mutable_solve() = *request;
    return stage_call(context, std::move(job), request->options(), caller, writer);
  });
}

grpc::Status Articulate3DService::Articulate(grpc::ServerContext* context,
                                             const pb::ArticulateRequest* request,
                                             grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "Articulate", Scope::kRun, [&](const Caller& caller) {
    pb::JobRequest job;
    *job.mutable_articulate() = *request;
    return stage_call(context, std::move(job), request->options(), caller, writer);
  });
}

grpc::Status Articulate3DService::RunDiagnostic(grpc::ServerContext* context,
                                                const pb::DiagnosticRequest* request,
                                                grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "RunDiagnostic", Scope::kRun, [&](const Caller& caller) {
    pb::JobRequest job;
    *job.mutable_diagnostic() = *request;
    return stage_call(context, std::move(job), request->options(), caller, writer);
  });
}

// ---------------------------------------------------------------------------------------------
// Jobs

grpc::Status Articulate3DService::GetJob(grpc::ServerContext* context, const pb::GetJobRequest* request,
                                         pb::Job* response) {
  return guarded(context, "GetJob", Scope::kRead, [&](const Caller& caller) {
    validate_job_id(request->job_id(), "job_id");
    auto info = jobs_.info(request->job_id(), caller);
    if (!info) not_found("job '{}' does not exist", request->job_id());
    *response = std::move(*info);
    return grpc::Status::OK;
  });
}

grpc::Status Articulate3DService::WatchJob(grpc::ServerContext* context,
                                           const pb::WatchJobRequest* request,
                                           grpc::ServerWriter<pb::JobEvent>* writer) {
  return guarded(context, "WatchJob", Scope::kRead, [&](const Caller& caller) {
    validate_job_id(request->job_id(), "job_id");
    if (request->after_sequence() < 0)
      invalid_argument("after_sequence {} is negative", request->after_sequence());
    auto job = jobs_.find(request->job_id(), caller);
    if (!job) not_found("job '{}' does not exist", request->job_id());
    context->AddInitialMetadata("a3d-job-id", job->id());
    return stream_events(context, job, request->after_sequence(), false, writer);
  });
}

grpc::Status Articulate3DService::CancelJob(grpc::ServerContext* context,
                                            const pb::CancelJobRequest* request, pb::Job* response) {
  return guarded(context, "CancelJob", Scope::kRun, [&](const Caller& caller) {
    validate_job_id(request->job_id(), "job_id");
    *response = jobs_.cancel(request->job_id(), caller);
    return grpc::Status::OK;
  });
}

grpc::Status Articulate3DService::ListJobs(grpc::ServerContext* context,
                                           const pb::ListJobsRequest* request,
                                           pb::ListJobsResponse* response) {
  return guarded(context, "ListJobs", Scope::kRead, [&](const Caller& caller) {
    if (request->limit() < 0 || request->limit() > 1000)
      invalid_argument("limit {} is outside [0, 1000]", request->limit());
    std::vector<pb::JobState> states;
    for (int s : request->states()) states.push_back(static_cast<pb::JobState>(s));
    for (pb::Job& job : jobs_.list(states, request->limit() == 0 ? 100 : request->limit(),
                                   request->created_before_unix_ms(), caller))
      *response->add_jobs() = std::move(job);
    return grpc::Status::OK;
  });
}

grpc::Status Articulate3DService::GetResult(grpc::ServerContext* context,
                                            const pb::GetResultRequest* request,
                                            grpc::ServerWriter<pb::ResultChunk>* writer) {
  return guarded(context, "GetResult", Scope::kRead, [&](const Caller& caller) {
    validate_job_id(request->job_id(), "job_id");
    auto found = jobs_.info(request->job_id(), caller);
    if (!found) not_found("job '{}' does not exist", request->job_id());
    const pb::Job info = std::move(*found);
    if (info.state() != pb::JOB_STATE_SUCCEEDED)
      fail(ErrorCode::kFailedPrecondition, "job '{}' is {}; only a succeeded job has a result",
           info.id(), pb::job_state_word(info.state()));
    const std::optional<std::string> bytes = jobs_.result(info);
    const int64_t total = static_cast<int64_t>(bytes->size());
    if (request->offset() < 0 || request->offset() > total)
      invalid_argument("offset {} is outside [0, {}]", request->offset(), total);
    if (request->chunk_bytes() < 0) invalid_argument("chunk_bytes {} is negative", request->chunk_bytes());
    const int64_t chunk = request->chunk_bytes() == 0
                              ? config_.result_chunk_bytes
                              : std::min<int64_t>(request->chunk_bytes(), config_.result_chunk_bytes);
    const std::string digest = info.result_sha256().empty() ? sha256_hex(*bytes) : info.result_sha256();
    int64_t offset = request->offset();
    do {
      pb::ResultChunk out;
      out.set_offset(offset);
      out.set_total_bytes(total);
      out.set_sha256(digest);
      const int64_t n = std::min(chunk, total - offset);
      out.set_data(bytes->substr(static_cast<size_t>(offset), static_cast<size_t>(n)));
      if (!writer->Write(out)) return grpc::Status(grpc::StatusCode::CANCELLED, "the call was cancelled");
      offset += n;
    } while (offset < total);
    return grpc::Status::OK;
  });
}

// ---------------------------------------------------------------------------------------------

grpc::Status Articulate3DService::UploadAsset(grpc::ServerContext* context,
                                              grpc::ServerReader<pb::UploadAssetChunk>* reader,
                                              pb::AssetRef* response) {
  return guarded(context, "UploadAsset", Scope::kRun, [&] {
    if (quota_) quota_->admit("upload");
    AssetStore::Upload upload(assets_, config_.max_asset_bytes);
    pb::UploadAssetChunk chunk;
    int64_t expected_size = 0;
    std::string expected_digest;
    bool first = true;
    while (reader->Read(&chunk)) {
      if (first) {
        expected_size = chunk.total_bytes();
        expected_digest = chunk.sha256();
        if (expected_size > config_.max_asset_bytes)
          invalid_argument("total_bytes {} is over the limit of {} bytes (max_asset_bytes)",
                           expected_size, config_.max_asset_bytes);
        first = false;
      }
      upload.append(chunk.data());
    }
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "upload cancelled");
    if (upload.size() == 0) invalid_argument("the upload is empty");
    if (expected_size > 0 && upload.size() != expected_size)
      invalid_argument("the upload has {} bytes, but total_bytes said {}", upload.size(), expected_size);
    const int64_t size = upload.size();
    bool present = false;
    const std::string digest = upload.commit(&present);
    if (!expected_digest.empty() && expected_digest != digest)
      invalid_argument("the upload's sha256 is {}, but the client said {}", digest, expected_digest);
    response->set_sha256(digest);
    response->set_size_bytes(size);
    response->set_already_present(present);
    spdlog::info("asset {} uploaded ({} bytes{})", digest, size, present ? ", already present" : "");
    return grpc::Status::OK;
  });
}

grpc::Status Articulate3DService::GetServerInfo(grpc::ServerContext* context,
                                                const pb::GetServerInfoRequest*,
                                                pb::ServerInfo* response) {
  return guarded(context, "GetServerInfo", Scope::kRead, [&] {
    response->set_version(A3D_VERSION);
    response->set_api_version("articulate3d.v1");
    for (const StageDescriptor& d : public_stages()) {
      pb::StageInfo* info = response->add_stages();
      info->set_name(d.name);
      info->set_heavy(d.heavy);
      if (const Stage* stage = stages_.find(d.kind)) {
        const StageStatus status = stage->status();
        info->set_serving(status.serving);
        info->set_detail(status.detail);
      } else {
        info->set_serving(false);
        info->set_detail(d.missing_detail);
      }
    }
    if (const Resident* resident = stages_.resident(); resident && !config_.model_dir.empty()) {
      const ResidentModel& m = resident->mvdream_info;
      pb::ModelInfo* model = response->add_models();
      model->set_name(m.name);
      model->set_path(m.path);
      model->set_config_json(m.config_json);
      model->set_loaded(m.loaded);
      model->set_detail(m.detail);
      model->set_precision(m.precision);
    }
    pb::Limits* limits = response->mutable_limits();
    limits->set_max_message_bytes(config_.max_message_bytes);
    limits->set_max_asset_bytes(config_.max_asset_bytes);
    limits->set_max_prompt_chars(config_.max_prompt_chars);
    limits->set_max_views(config_.max_views);
    limits->set_max_image_size(config_.max_image_size);
    limits->set_max_queue(config_.max_queue);
    limits->set_max_steps(config_.max_steps);
    limits->set_inline_result_bytes(config_.inline_result_bytes);
    limits->set_result_chunk_bytes(config_.result_chunk_bytes);
    limits->set_max_more_prompts(config_.max_more_prompts);
    limits->set_max_timeout_s(config_.max_timeout_s);
    limits->set_max_job_id_chars(kMaxJobIdChars);
    limits->set_max_texture_pixels(config_.max_texture_pixels);
    response->set_heavy_slots(config_.heavy_slots);
    response->set_light_workers(config_.light_workers);
    response->set_intra_op_threads(intra_op_threads_);
    response->set_auth_required(auth_.enabled());
    response->set_tls(tls_);
    response->set_draining(jobs_.draining());
    response->set_queue_depth(jobs_.queue_depth());
    response->set_store_writable(jobs_.store().writable());
    response->set_store_detail(jobs_.store().fault());
    return grpc::Status::OK;
  });
}

}  // namespace a3d::server
