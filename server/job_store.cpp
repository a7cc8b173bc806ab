#include "server/job_store.h"

#include <spdlog/spdlog.h>

#include "server/config.h"
#include "server/job_store_postgres.h"
#include "server/job_store_sqlite.h"

namespace a3d::server {

void JobStore::note_write(bool ok, const std::string& fault) {
  if (writable_.load() == ok && ok) return;  // the common case: no lock on a healthy store
  std::function<void(bool, const std::string&)> listener;
  {
    std::lock_guard lock(fault_mu_);
    const bool changed = writable_.exchange(ok) != ok;
    fault_ = fault;
    if (!changed) return;
    listener = listener_;
  }
  if (ok) spdlog::info("job store {} is writable again", describe());
  else spdlog::error("job store {} cannot be written: {}", describe(), fault);
  if (listener) listener(ok, fault);
}

std::string JobStore::fault() const {
  std::lock_guard lock(fault_mu_);
  return fault_;
}

void JobStore::set_listener(std::function<void(bool, const std::string&)> listener) {
  std::lock_guard lock(fault_mu_);
  listener_ = std::move(listener);
}

std::string referenced_asset(const pb::JobRequest& request) {
  const google::protobuf::Reflection* r = request.GetReflection();
  const google::protobuf::FieldDescriptor* which =
      request.GetDescriptor()->FindFieldByNumber(static_cast<int>(request.request_case()));
  if (!which || which->type() != google::protobuf::FieldDescriptor::TYPE_MESSAGE) return {};
  const google::protobuf::Message& inner = r->GetMessage(request, which);
  const google::protobuf::FieldDescriptor* asset = inner.GetDescriptor()->FindFieldByName("asset");
  if (!asset || asset->type() != google::protobuf::FieldDescriptor::TYPE_MESSAGE) return {};
  return static_cast<const pb::AssetInput&>(inner.GetReflection()->GetMessage(inner, asset)).sha256();
}

bool is_postgres_store(const std::string& job_store) {
  return job_store.rfind("postgresql://", 0) == 0 || job_store.rfind("postgres://", 0) == 0 ||
         job_store.find('=') != std::string::npos;
}

std::unique_ptr<JobStore> open_job_store(const ServerConfig& config) {
  if (config.job_store.empty() || config.job_store == "sqlite")
    return std::make_unique<SqliteJobStore>(config.data_dir);
  if (!is_postgres_store(config.job_store))
    fail(ErrorCode::kInvalidArgument,
         "job_store: '{}' is neither \"sqlite\" nor a PostgreSQL connection string "
         "(postgresql://host/db)", config.job_store);
  PostgresOptions options;
  options.conninfo = config.job_store;
  options.password_file = config.job_store_password_file;
  options.connections = config.job_store_connections;
  return std::make_unique<PostgresJobStore>(options);
}

}  // namespace a3d::server
