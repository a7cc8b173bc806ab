// The Articulate3D gRPC service: authorisation, validation at the boundary, and the translation
// between RPCs and jobs. All error → status mapping goes through error_map.h.
#pragma once

#include <atomic>
#include <string>

#include "articulate3d/v1/articulate3d.grpc.pb.h"
#include "server/asset_store.h"
#include "server/auth.h"
#include "server/config.h"
#include "server/data_quota.h"
#include "server/job_manager.h"
#include "server/metrics.h"
#include "server/stage.h"

namespace a3d::server {

namespace pb = articulate3d::v1;

class Articulate3DService final : public pb::Articulate3D::Service {
 public:
  Articulate3DService(const ServerConfig& config, JobManager& jobs, AssetStore& assets,
                      const StageRegistry& stages, const Authorizer& auth, Metrics& metrics);

  grpc::Status Render(grpc::ServerContext* context, const pb::RenderRequest* request,
                      grpc::ServerWriter<pb::JobEvent>* writer) override;
  grpc::Status Generate(grpc::ServerContext* context, const pb::GenerateRequest* request,
                        grpc::ServerWriter<pb::JobEvent>* writer) override;
  grpc::Status DetectKeypoints(grpc::ServerContext* context,
                               const pb::DetectKeypointsRequest* request,
                               grpc::ServerWriter<pb::JobEvent>* writer) override;
  grpc::Status SolvePose(grpc::ServerContext* context, const pb::SolvePoseRequest* request,
                         grpc::ServerWriter<pb::JobEvent>* writer) override;
  grpc::Status Articulate(grpc::ServerContext* context, const pb::ArticulateRequest* request,
                          grpc::ServerWriter<pb::JobEvent>* writer) override;
  grpc::Status RunDiagnostic(grpc::ServerContext* context, const pb::DiagnosticRequest* request,
                             grpc::ServerWriter<pb::JobEvent>* writer) override;

  grpc::Status GetJob(grpc::ServerContext* context, const pb::GetJobRequest* request,
                      pb::Job* response) override;
  grpc::Status WatchJob(grpc::ServerContext* context, const pb::WatchJobRequest* request,
                        grpc::ServerWriter<pb::JobEvent>* writer) override;
  grpc::Status CancelJob(grpc::ServerContext* context, const pb::CancelJobRequest* request,
                         pb::Job* response) override;
  grpc::Status ListJobs(grpc::ServerContext* context, const pb::ListJobsRequest* request,
                        pb::ListJobsResponse* response) override;
  grpc::Status GetResult(grpc::ServerContext* context, const pb::GetResultRequest* request,
                         grpc::ServerWriter<pb::ResultChunk>* writer) override;
  grpc::Status UploadAsset(grpc::ServerContext* context,
                           grpc::ServerReader<pb::UploadAssetChunk>* reader,
                           pb::AssetRef* response) override;
  grpc::Status GetServerInfo(grpc::ServerContext* context, const pb::GetServerInfoRequest* request,
                             pb::ServerInfo* response) override;

  void set_tls(bool tls) { tls_ = tls; }
  void set_quota(DataQuota* quota) { quota_ = quota; }
  void set_intra_op_threads(int threads) { intra_op_threads_ = threads; }

 private:
  template <typename Body>
  grpc::Status guarded(grpc::ServerContext* context, const char* method, Scope scope, Body&& body);
  grpc::Status stage_call(grpc::ServerContext* context, pb::JobRequest request,
                          const pb::JobOptions& options, const Caller& caller,
                          grpc::ServerWriter<pb::JobEvent>* writer);
  grpc::Status stream_events(grpc::ServerContext* context, const std::shared_ptr<Job>& job,
                             int64_t after_sequence, bool cancel_on_disconnect,
                             grpc::ServerWriter<pb::JobEvent>* writer);
  void canonicalize_asset(pb::AssetInput* asset);

  const ServerConfig& config_;
  JobManager& jobs_;
  AssetStore& assets_;
  const StageRegistry& stages_;
  const Authorizer& auth_;
  Metrics& metrics_;
  std::atomic<bool> tls_{false};
  std::atomic<int> intra_op_threads_{0};
  DataQuota* quota_ = nullptr;
};

}  // namespace a3d::server
