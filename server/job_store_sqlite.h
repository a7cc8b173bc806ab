// The embedded job store: SQLite (WAL) in data_dir/jobs.db for job metadata and the event log,
// one file per finished result under data_dir/results/ (temp file + rename). One process only.
#pragma once

#include <atomic>
#include <mutex>
#include <string>

#include "server/job_store.h"

struct sqlite3;

namespace a3d::server {

class SqliteJobStore final : public JobStore {
 public:
  // Opens (or creates) the store in `dir`. Throws kFailedPrecondition for a jobs.db that is
  // empty (0 bytes), not SQLite, or SQLite of something else: starting afresh over it would lose
  // every job silently. Removes the temp files a crash left in results/.
  explicit SqliteJobStore(const std::string& dir);
  ~SqliteJobStore() override;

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
  // Result files (kept as a running count) plus jobs.db and its WAL (stat'ed).
  int64_t data_bytes() const override;
  std::vector<std::string> referenced_assets() const override;
  int expire(int64_t finished_before_ms, int max_kept) override;
  bool remove_if(const std::string& id, pb::JobState state) override;

  std::string result_path(const std::string& id) const;

 private:
  void open_schema(const std::string& path);
  void remove_temp_files();
  void probe_writable();
  void exec(const char* sql) const;
  void rollback_quietly() const;
  void remove_job_locked(const std::string& id);

  std::string dir_;
  sqlite3* db_ = nullptr;
  mutable std::mutex mu_;
  std::atomic<int64_t> result_bytes_{0};
};

}  // namespace a3d::server
