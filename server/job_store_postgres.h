// The shared job store: PostgreSQL, one database for every replica of a deployment. Records,
// events and results live in tables (a3d_jobs, a3d_events, a3d_results); the schema is
// versioned (a3d_schema_migrations) and created or migrated at start-up by whichever replica
// comes first, under a transaction-scoped advisory lock so that replicas starting together
// apply each step exactly once.
#pragma once

#include <memory>
#include <string>

#include "server/job_store.h"
#include "server/pg.h"

namespace a3d::server {

struct PostgresOptions {
  std::string conninfo;       // postgresql://… URI or libpq key=value string, no password
  std::string password_file;  // "" = libpq's PGPASSWORD / PGPASSFILE
  int connections = 4;        // the pool's size
};

class PostgresJobStore final : public JobStore {
 public:
  // The schema version this server writes; a database at a later version is refused.
  static constexpr int kSchemaVersion = 1;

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

 private:
  void migrate();

  std::unique_ptr<pg::Pool> pool_;
};

// Reads a password file: its first line, without the line end. Throws kInvalidArgument naming
// job_store_password_file when it cannot be read or is empty.
std::string read_password_file(const std::string& path);

}  // namespace a3d::server
