// The shared job store: PostgreSQL, one database for every replica of a deployment. Records,
// events and results live in tables (a3d_jobs, a3d_events, a3d_results); the schema is
// versioned (a3d_schema_migrations) and created or migrated at start-up by whichever replica
// comes first, under a transaction-scoped advisory lock so that replicas starting together
// apply each step exactly once.
#pragma once

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>

#include "server/job_store.h"
#include "server/pg.h"
#include "server/shared_assets.h"
#include "server/shared_queue.h"

namespace a3d::server {

struct PostgresOptions {
  std::string conninfo;       // postgresql://… URI or libpq key=value string, no password
  std::string password_file;  // "" = libpq's PGPASSWORD / PGPASSFILE
  int connections = 4;        // the pool's size
};

class PostgresJobStore final : public JobStore, public SharedQueue, public SharedAssets {
 public:
  // The schema version this server writes; a database at a later version is refused.
  static constexpr int kSchemaVersion = 3;

  // Connects, then creates or migrates the schema. Throws kInvalidArgument for a bad connection
  // string or password file and kFailedPrecondition (naming job_store) when the database cannot
  // be reached, refuses the credentials, or has a schema newer than kSchemaVersion.
  explicit PostgresJobStore(const PostgresOptions& options);
  ~PostgresJobStore() override;

  std::string describe() const override;
  void insert(const StoredJob& job) override;
  void insert_with_event(const StoredJob& job, const pb::JobEvent& event) override;
  void update(const pb::Job& info) override;
  void append_event(const pb::JobEvent& event) override;
  void update_with_event(const pb::Job& info, const pb::JobEvent& event) override;
  void replace_ending(const pb::Job& info, const pb::JobEvent& event) override;
  std::optional<StoredJob> load(const std::string& id) const override;
  std::vector<pb::JobEvent> events(const std::string& id, int64_t after_sequence) const override;
  std::vector<pb::Job> list(const std::vector<pb::JobState>& states, int limit,
                            int64_t created_before_ms,
                            const std::optional<std::string>& owner = std::nullopt) const override;
  std::vector<StoredJob> unfinished() const override;
  std::string write_result(const std::string& id, const std::string& bytes) override;
  int64_t result_size(const std::string& id) const override;
  std::optional<std::string> read_result(const std::string& id) const override;
  // The tables' size on disk (with indexes and TOAST): the whole deployment's, not one replica's.
  int64_t data_bytes() const override;
  std::vector<std::string> referenced_assets() const override;
  int expire(int64_t finished_before_ms, int max_kept) override;
  bool remove_if(const std::string& id, pb::JobState state) override;

  // The schema version the database is at (for tests and GetServerInfo).
  int schema_version() const;

  // SharedQueue (shared_queue.h, job_store_postgres_queue.cpp).
  SharedQueue* shared() override { return this; }
  const std::string& replica() const override { return replica_; }
  int enqueue(const StoredJob& job, const pb::JobEvent& event, bool heavy, int max_queue,
              bool* accepted) override;
  int queue_depth(bool heavy) const override;
  std::optional<ClaimedJob> claim(bool heavy, std::chrono::milliseconds lease) override;
  std::vector<std::string> renew(std::chrono::milliseconds lease) override;
  void release(const std::string& id) override;
  std::vector<Recovered> recover_expired(bool requeue, const pb::JobError& error) override;
  std::optional<pb::Job> cancel_queued(const std::string& id, const pb::JobError& error) override;
  void request_cancel(const std::string& id) override;
  std::vector<Notice> wait_notices(std::chrono::milliseconds timeout) override;
  void finish_with_result(const pb::Job& info, const pb::JobEvent& event,
                          const std::string& bytes) override;

  // SharedAssets (a3d_assets).
  SharedAssets* shared_assets() override { return this; }
  void put_asset(const std::string& sha256, const std::string& bytes) override;
  bool has_asset(const std::string& sha256) const override;
  std::optional<std::string> get_asset(const std::string& sha256) const override;
  int64_t remove_unreferenced_assets(const std::vector<std::string>& referenced, double min_age_s) override;

 private:
  void migrate();
  static std::string make_replica_name();
  std::optional<std::string> lease_of(const std::string& id) const;
  void drop_lease(const std::string& id);
  // The record's update and an event's insert, checking the lease when this replica holds one
  // (LeaseLost when it is gone). An ending clears the lease.
  void update_leased(pg::Connection& c, const pb::Job& info);
  void insert_event_leased(pg::Connection& c, const pb::JobEvent& event, bool checked = false);
  // Drops the lease of a job whose ending was just committed.
  void after_write(const pb::Job& info);

  pg::ConnectOptions connect_;
  std::unique_ptr<pg::Pool> pool_;
  const std::string replica_ = make_replica_name();
  std::atomic<uint64_t> claims_{0};
  mutable std::mutex leases_mu_;
  std::map<std::string, std::string> leases_;  // job id -> lease token; guarded by leases_mu_
  std::set<std::string> reported_lost_;         // leases renew() found gone; guarded by leases_mu_
  std::unique_ptr<pg::Connection> listener_;   // LISTENs; used by wait_notices' caller only
};

// Reads a password file: its first line, without the line end. Throws kInvalidArgument naming
// job_store_password_file when it cannot be read or is empty.
std::string read_password_file(const std::string& path);

}  // namespace a3d::server
