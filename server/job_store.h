// Durable job records: SQLite (WAL) for job metadata and the event log, one file per finished
// result under results/. A finished result is written (temp file + rename) before the job is
// marked succeeded, so a crash never leaves a succeeded job without its result.
//
// Storage faults are errors of the write that met them, never of the process: a full volume
// (ENOSPC, EDQUOT, or EFBIG under a file-size limit; SQLITE_FULL) throws kResourceExhausted
// naming the data directory, other I/O failures kInternal. The store remembers whether its last
// write failed (writable()) and tells a listener when that changes, for health and metrics.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"

struct sqlite3;

namespace a3d::server {

namespace pb = articulate3d::v1;

struct StoredJob {
  pb::Job info;
  pb::JobRequest request;
  std::string request_digest;
  std::string owner;  // the principal that created it (see auth.h); "" = no owner
};

class JobStore {
 public:
  // Opens (or creates) the store in `dir`. Throws kFailedPrecondition for a jobs.db that is
  // empty (0 bytes), not SQLite, or SQLite of something else: starting afresh over it would lose
  // every job silently. Removes the temp files a crash left in results/.
  explicit JobStore(const std::string& dir);
  ~JobStore();
  JobStore(const JobStore&) = delete;
  JobStore& operator=(const JobStore&) = delete;

  void insert(const StoredJob& job);
  // Inserts the record and its first event in one transaction: a job is never stored without it.
  void insert_with_event(const StoredJob& job, const pb::JobEvent& event);
  void update(const pb::Job& info);
  void append_event(const pb::JobEvent& event);
  // Updates the record and appends its event in one transaction.
  void update_with_event(const pb::Job& info, const pb::JobEvent& event);

  // Replaces the record and its final event (same sequence number) in one transaction.
  void replace_ending(const pb::Job& info, const pb::JobEvent& event);

  std::optional<StoredJob> load(const std::string& id) const;
  std::vector<pb::JobEvent> events(const std::string& id, int64_t after_sequence) const;
  // Newest first. `owner` set: only that principal's jobs and jobs without an owner.
  std::vector<pb::Job> list(const std::vector<pb::JobState>& states, int limit,
                            int64_t created_before_ms,
                            const std::optional<std::string>& owner = std::nullopt) const;
  // Jobs that were queued or running when the server last stopped, oldest first.
  std::vector<StoredJob> unfinished() const;

  // Returns the SHA-256 (hex) of `bytes`, to be stored with the job's record.
  std::string write_result(const std::string& id, const std::string& bytes);
  // The size of the stored result file, -1 if there is none.
  int64_t result_size(const std::string& id) const;
  std::optional<std::string> read_result(const std::string& id) const;
  std::string result_path(const std::string& id) const;

  // Bytes on disk: result files (kept as a running count) plus jobs.db and its WAL (stat'ed).
  int64_t data_bytes() const;
  // The asset digests that stored jobs refer to (their requests keep them after canonicalisation).
  std::vector<std::string> referenced_assets() const;

  // False after a write failed, until a write succeeds again; `fault()` says what failed.
  bool writable() const { return writable_.load(); }
  std::string fault() const;
  // Called (outside the store's lock) whenever writable() changes; nullptr removes it.
  void set_listener(std::function<void(bool writable, const std::string& fault)> listener);

  // Deletes finished jobs (records, events, results) finished before `finished_before_ms`, and
  // beyond the newest `max_kept` finished ones. Returns how many were removed.
  int expire(int64_t finished_before_ms, int max_kept);
  // Deletes one job (record, events, result file) if it is in `state`; true if it was.
  bool remove_if(const std::string& id, pb::JobState state);

 private:
  void open_schema(const std::string& path);
  void remove_temp_files();
  void probe_writable();
  void exec(const char* sql) const;
  void rollback_quietly() const;
  // Runs one write, recording whether the store is writable.
  template <typename Body>
  void write(Body&& body);
  void note_write(bool ok, const std::string& fault);
  void remove_job_locked(const std::string& id);

  std::string dir_;
  sqlite3* db_ = nullptr;
  mutable std::mutex mu_;
  std::atomic<bool> writable_{true};
  std::atomic<int64_t> result_bytes_{0};
  mutable std::mutex fault_mu_;
  std::string fault_;  // guarded by fault_mu_
  std::function<void(bool, const std::string&)> listener_;  // guarded by fault_mu_
};

}  // namespace a3d::server
