#include "server/server_app.h"

#include <fstream>
#include <map>
#include <mutex>
#include <sstream>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/ext/health_check_service_server_builder_option.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/support/server_interceptor.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/threads.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "server/asset_store.h"
#include "server/auth.h"
#include "server/data_quota.h"
#include "server/job_manager.h"
#include "server/job_store.h"
#include "server/metrics.h"
#include "server/resident.h"
#include "server/service.h"
#include "server/stage.h"

namespace a3d::server {
namespace {

constexpr const char* kServiceName = "articulate3d.v1.Articulate3D";

std::string read_text(const std::string& path, const char* what) {
  std::ifstream in(path);
  if (!in) invalid_argument("{} '{}' cannot be read", what, path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::shared_ptr<grpc::ServerCredentials> credentials(const ServerConfig& config) {
  if (config.tls_cert_file.empty()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions options;
  options.pem_key_cert_pairs.push_back(
      {read_text(config.tls_key_file, "tls_key_file"), read_text(config.tls_cert_file, "tls_cert_file")});
  if (!config.tls_client_ca_file.empty()) {
    options.pem_root_certs = read_text(config.tls_client_ca_file, "tls_client_ca_file");
    options.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(options);
}

// gRPC answers a request it cannot parse with INTERNAL and no message; proto3 refuses a string
// field that is not valid UTF-8 that way, before any handler runs. Every status the service
// itself returns carries a message, so an empty INTERNAL is that refusal: it becomes the
// INVALID_ARGUMENT it is, with a message a client can act on.
class UnparsableRequestInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit UnparsableRequestInterceptor(const char* method) : method_(method ? method : "?") {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(grpc::experimental::InterceptionHookPoints::PRE_SEND_STATUS)) {
      const grpc::Status status = methods->GetSendStatus();
      if (status.error_code() == grpc::StatusCode::INTERNAL && status.error_message().empty()) {
        spdlog::debug("{}: request could not be parsed", method_);
        methods->ModifySendStatus(grpc::Status(
            grpc::StatusCode::INVALID_ARGUMENT,
            fmt::format("{}: the request could not be parsed: a string field (a job id, a prompt) "
                        "is not valid UTF-8, or the message is malformed", method_)));
      }
    }
    methods->Proceed();
  }

 private:
  std::string method_;
};

class UnparsableRequestInterceptorFactory final
    : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new UnparsableRequestInterceptor(info->method());
  }
};

// The health statuses again, for the plaintext health-only port: Kubernetes' gRPC probes cannot
// present a client certificate, so with (mutual) TLS on they need a port without it. Check only
// (what probes call); every status is set wherever the main health service's is.
class HealthMirror final : public grpc::health::v1::Health::Service {
 public:
  void set(const std::string& service, bool serving) {
    std::lock_guard lock(mu_);
    if (!shut_down_) statuses_[service] = serving;
  }
  void set_all(bool serving) {
    std::lock_guard lock(mu_);
    if (shut_down_) return;
    for (auto& [name, status] : statuses_) status = serving;
    statuses_[""] = serving;
  }
  void shutdown() {  // like HealthCheckServiceInterface::Shutdown: NOT_SERVING from now on
    std::lock_guard lock(mu_);
    for (auto& [name, status] : statuses_) status = false;
    shut_down_ = true;
  }
  grpc::Status Check(grpc::ServerContext*, const grpc::health::v1::HealthCheckRequest* request,
                     grpc::health::v1::HealthCheckResponse* response) override {
    std::lock_guard lock(mu_);
    auto it = statuses_.find(request->service());
    if (it == statuses_.end()) return grpc::Status(grpc::StatusCode::NOT_FOUND, "unknown service");
    response->set_status(it->second ? grpc::health::v1::HealthCheckResponse::SERVING
                                    : grpc::health::v1::HealthCheckResponse::NOT_SERVING);
    return grpc::Status::OK;
  }

 private:
  std::mutex mu_;
  std::map<std::string, bool> statuses_;
  bool shut_down_ = false;
};

}  // namespace

struct ServerApp::Parts {
  Metrics metrics;
  std::unique_ptr<JobStore> store;
  std::unique_ptr<AssetStore> assets;
  StageRegistry stages;
  Authorizer auth;
  std::unique_ptr<JobManager> jobs;
  std::unique_ptr<DataQuota> quota;
  std::unique_ptr<Articulate3DService> service;
  std::unique_ptr<grpc::Server> server;
  std::unique_ptr<MetricsHttpServer> metrics_http;
  HealthMirror health_mirror;
  std::unique_ptr<grpc::Server> health_server;  // the plaintext health-only port, if any
  int port = 0;
  int health_port = 0;
  bool stopped = false;
};

ServerApp::ServerApp(ServerConfig config) : config_(std::move(config)), parts_(std::make_unique<Parts>()) {}

ServerApp::~ServerApp() {
  if (parts_ && parts_->server && !parts_->stopped) drain_and_stop();
}

void ServerApp::start() {
  validate(config_);
  Parts& p = *parts_;
  p.auth = Authorizer::from_config(config_.auth_tokens_file, config_.auth_tokens);
  if (!p.auth.enabled()) spdlog::warn("no auth tokens configured: every caller is allowed");

  ThreadSettings threads;
  const int cores = hardware_cores();
  threads.intra_op = config_.intra_op_threads > 0
                         ? config_.intra_op_threads
                         : std::max(1, cores / std::max(1, config_.heavy_slots));
  threads.render = config_.render_threads;
  threads.solve = config_.solve_threads;
  threads = resolve(threads);
  apply_render_threads(threads);

  p.store = open_job_store(config_);
  p.assets = std::make_unique<AssetStore>(config_.data_dir + "/assets");
  p.assets->set_shared(p.store->shared_assets());
  StageEnvironment environment{&config_, threads, p.assets.get(), load_resident(config_, threads)};
  p.stages = make_stage_registry(environment);
  p.jobs = std::make_unique<JobManager>(config_, *p.store, p.stages, p.metrics);
  p.quota = std::make_unique<DataQuota>(config_, *p.store, *p.assets, [jobs = p.jobs.get()] { jobs->expire_now(); });
  if (p.quota->enabled()) p.jobs->set_admission_check([quota = p.quota.get()] { quota->admit("job"); });
  p.service = std::make_unique<Articulate3DService>(config_, *p.jobs, *p.assets, p.stages, p.auth,
                                                    p.metrics);
  p.service->set_tls(!config_.tls_cert_file.empty());
  if (p.quota->enabled()) p.service->set_quota(p.quota.get());
  p.service->set_intra_op_threads(threads.intra_op);

  grpc::EnableDefaultHealthCheckService(true);
  if (config_.reflection) {
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    // Reflection describes what is in protobuf's generated pool. grpc++'s default health service
    // is not built from generated protobuf code, so grpc.health.v1.Health is listed but its file
    // is only in the pool if our generated copy (proto/grpc/health) is linked and registered:
    // touching its descriptor does both, and grpcurl-style tools can describe every service.
    (void)grpc::health::v1::HealthCheckRequest::descriptor();
  }
  grpc::ServerBuilder builder;
  // Meshes and 8 views exceed gRPC's 4 MB default; both ends set the limit explicitly.
  builder.SetMaxReceiveMessageSize(static_cast<int>(config_.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(config_.max_message_bytes));
  builder.AddListeningPort(config_.listen, credentials(config_), &p.port);
  builder.RegisterService(p.service.get());
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> interceptors;
  interceptors.push_back(std::make_unique<UnparsableRequestInterceptorFactory>());
  builder.experimental().SetInterceptorCreators(std::move(interceptors));
  p.server = builder.BuildAndStart();
  if (!p.server || p.port == 0)
    fail(ErrorCode::kFailedPrecondition, "listen: cannot bind '{}'", config_.listen);

  grpc::HealthCheckServiceInterface* health = p.server->GetHealthCheckService();
  HealthMirror* mirror = &p.health_mirror;
  auto set_health = [health, mirror](const std::string& service, bool serving) {
    health->SetServingStatus(service, serving);
    mirror->set(service, serving);
  };
  // NOT_SERVING until the job store is recovered and the stages are up.
  health->SetServingStatus(false);
  mirror->set_all(false);
  // The store's own health: a full volume refuses new jobs but keeps reads going, so it is a
  // service of its own rather than readiness (which would take reads away too).
  const std::string store_service = std::string(kServiceName) + "/store";
  p.metrics.describe("a3d_store_writable", Metrics::Type::kGauge,
                     "1 while the job store can be written, 0 after a write failed (full volume)");
  p.metrics.set("a3d_store_writable", {}, p.store->writable() ? 1 : 0);
  p.store->set_listener([set_health, store_service, &metrics = p.metrics](bool writable, const std::string&) {
    set_health(store_service, writable);
    metrics.set("a3d_store_writable", {}, writable ? 1 : 0);
  });
  if (!config_.health_listen.empty()) {
    grpc::ServerBuilder health_builder;
    // Only the mirror: the default health service (enabled above for every server) is not added.
    health_builder.SetOption(std::make_unique<grpc::HealthCheckServiceServerBuilderOption>(nullptr));
    health_builder.AddListeningPort(config_.health_listen, grpc::InsecureServerCredentials(), &p.health_port);
    health_builder.RegisterService(&p.health_mirror);
    p.health_server = health_builder.BuildAndStart();
    if (!p.health_server || p.health_port == 0)
      fail(ErrorCode::kFailedPrecondition, "health_listen: cannot bind '{}'", config_.health_listen);
  }
  p.jobs->start();
  // SetServingStatus(bool) sets every service, so the per-stage statuses come after it.
  health->SetServingStatus(true);
  mirror->set_all(true);
  set_health(kServiceName, true);
  set_health(store_service, p.store->writable());
  for (const StageDescriptor& d : public_stages()) {
    const Stage* stage = p.stages.find(d.kind);
    set_health(std::string(kServiceName) + "/" + d.name, stage && stage->status().serving);
  }

  if (!config_.metrics_listen.empty())
    p.metrics_http = std::make_unique<MetricsHttpServer>(p.metrics, config_.metrics_listen);
  if (!config_.port_file.empty()) {
    const std::string temp = config_.port_file + ".tmp";
    std::ofstream(temp) << p.port << "\n";
    std::rename(temp.c_str(), config_.port_file.c_str());  // readers never see a partial file
  }
  spdlog::info("serving on port {} (tls {}, auth {}, heavy slots {}, light workers {}, "
               "intra-op threads {}, metrics {}, health port {})",
               p.port, config_.tls_cert_file.empty() ? "off" : "on",
               p.auth.enabled() ? "on" : "off", config_.heavy_slots, config_.light_workers,
               threads.intra_op, p.metrics_http ? std::to_string(p.metrics_http->port()) : "off",
               p.health_server ? std::to_string(p.health_port) : "off");
}

int ServerApp::port() const { return parts_->port; }
int ServerApp::metrics_port() const { return parts_->metrics_http ? parts_->metrics_http->port() : 0; }

void ServerApp::drain_and_stop() {
  Parts& p = *parts_;
  if (p.stopped) return;
  p.stopped = true;
  spdlog::info("draining (grace {} s)", config_.drain_grace_s);
  // Probes see NOT_SERVING first, so load balancers stop routing here while jobs finish.
  p.server->GetHealthCheckService()->Shutdown();
  p.health_mirror.shutdown();
  p.jobs->drain(std::chrono::milliseconds(static_cast<int64_t>(config_.drain_grace_s * 1000)));
  p.server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
  p.metrics_http.reset();
  if (p.health_server) p.health_server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
  p.jobs.reset();
  p.store->set_listener(nullptr);
  spdlog::info("stopped");
}

}  // namespace a3d::server
