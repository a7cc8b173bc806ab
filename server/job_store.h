// Durable job records behind one contract, with two implementations chosen by configuration
// (open_job_store): SQLite in data_dir for one process (the default, nothing to set up), and
// PostgreSQL for a deployment of interchangeable replicas that share one database.
//
// Every implementation keeps, per job: the record (pb::Job + its canonical request, digest and
// owner), an event log numbered 1, 2, 3 … with no gaps or duplicates (a second event under a
// taken sequence number is refused), and at most one result. A finished result is stored before
// the job is marked succeeded, so a crash never leaves a succeeded job without its result.
//
// Storage faults are errors of the write that met them, never of the process: a full volume or
// database throws kResourceExhausted, a database that cannot be reached kUnavailable, a taken
// key kFailedPrecondition, the rest kInternal; each names the store. The store remembers
// whether its last write failed (writable()) and tells a listener when that changes, for health
// and metrics.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"
#include "core/error.h"

namespace a3d::server {

namespace pb = articulate3d::v1;
struct ServerConfig;
class SharedQueue;
class SharedAssets;

// A write for a job whose lease this replica no longer holds (a shared store, shared_queue.h):
// another replica recovered the job, and nothing of this replica's run of it may be recorded.
class LeaseLost : public Error {
 public:
  explicit LeaseLost(const std::string& message) : Error(ErrorCode::kUnavailable, message) {}
};

struct StoredJob {
  pb::Job info;
  pb::JobRequest request;
  std::string request_digest;
  std::string owner;  // the principal that created it (see auth.h); "" = no owner
};

class JobStore {
 public:
  virtual ~JobStore() = default;
  JobStore(const JobStore&) = delete;
  JobStore& operator=(const JobStore&) = delete;

  // Where the store lives, for logs and errors ("SQLite 'dir/jobs.db'", "PostgreSQL host/db").
  virtual std::string describe() const = 0;

  // Throws kFailedPrecondition when the id is taken.
  virtual void insert(const StoredJob& job) = 0;
  // Inserts the record and its first event in one transaction: a job is never stored without it.
  virtual void insert_with_event(const StoredJob& job, const pb::JobEvent& event) = 0;
  virtual void update(const pb::Job& info) = 0;
  // Throws kFailedPrecondition when the job already has an event with that sequence number.
  virtual void append_event(const pb::JobEvent& event) = 0;
  // Updates the record and appends its event in one transaction.
  virtual void update_with_event(const pb::Job& info, const pb::JobEvent& event) = 0;
  // Replaces the record and its final event (same sequence number) in one transaction.
  virtual void replace_ending(const pb::Job& info, const pb::JobEvent& event) = 0;

  virtual std::optional<StoredJob> load(const std::string& id) const = 0;
  // In sequence order.
  virtual std::vector<pb::JobEvent> events(const std::string& id, int64_t after_sequence) const = 0;
  // Newest first. `owner` set: only that principal's jobs and jobs without an owner.
  virtual std::vector<pb::Job> list(const std::vector<pb::JobState>& states, int limit,
                                    int64_t created_before_ms,
                                    const std::optional<std::string>& owner = std::nullopt) const = 0;
  // Jobs that are queued or running (after a restart: that were when the server stopped),
  // oldest first.
  virtual std::vector<StoredJob> unfinished() const = 0;

  // Stores the job's result, replacing one stored before; returns its SHA-256 (hex), to be
  // stored with the job's record.
  virtual std::string write_result(const std::string& id, const std::string& bytes) = 0;
  // The size of the stored result, -1 if there is none.
  virtual int64_t result_size(const std::string& id) const = 0;
  virtual std::optional<std::string> read_result(const std::string& id) const = 0;

  // Bytes the store holds (records, events, results), for the storage quota.
  virtual int64_t data_bytes() const = 0;
  // The asset digests that stored jobs refer to (their requests keep them after canonicalisation).
  virtual std::vector<std::string> referenced_assets() const = 0;

  // Deletes finished jobs (records, events, results) finished before `finished_before_ms`, and
  // beyond the newest `max_kept` finished ones. Returns how many were removed.
  virtual int expire(int64_t finished_before_ms, int max_kept) = 0;
  // Deletes one job (record, events, result) if it is in `state`; true if it was.
  virtual bool remove_if(const std::string& id, pb::JobState state) = 0;

  // The deployment-wide queue when replicas share this store (see shared_queue.h); nullptr for
  // a store of one process, whose queue is the JobManager's own.
  virtual SharedQueue* shared() { return nullptr; }
  // Uploaded assets kept for every replica (shared_assets.h); nullptr: data_dir/assets only.
  virtual SharedAssets* shared_assets() { return nullptr; }

  // False after a write failed, until a write succeeds again; `fault()` says what failed.
  bool writable() const { return writable_.load(); }
  std::string fault() const;
  // Called (outside the store's lock) whenever writable() changes; nullptr removes it.
  void set_listener(std::function<void(bool writable, const std::string& fault)> listener);

 protected:
  JobStore() = default;
  // Runs one write, recording whether the store is writable. A refused duplicate
  // (kFailedPrecondition) is the caller's mistake and a lost lease the job's fate, neither a
  // fault of the store.
  template <typename Body>
  void write(Body&& body) {
    try {
      body();
    } catch (const LeaseLost&) {
      throw;
    } catch (const Error& e) {
      if (e.code() != ErrorCode::kFailedPrecondition) note_write(false, e.what());
      throw;
    }
    note_write(true, {});
  }
  void note_write(bool ok, const std::string& fault);

 private:
  std::atomic<bool> writable_{true};
  mutable std::mutex fault_mu_;
  std::string fault_;  // guarded by fault_mu_
  std::function<void(bool, const std::string&)> listener_;  // guarded by fault_mu_
};

// The asset digest a stored request refers to ("" when it names none): every stage request that
// takes an asset has it as field `asset` (an AssetInput).
std::string referenced_asset(const pb::JobRequest& request);

// True when `job_store` names a PostgreSQL database (a postgresql:// or postgres:// URI, or a
// libpq "key=value" connection string).
bool is_postgres_store(const std::string& job_store);

// The store the configuration names: PostgreSQL when config.job_store is a connection string
// (the password from config.job_store_password_file or libpq's PGPASSWORD / PGPASSFILE), else
// SQLite in config.data_dir. Throws kFailedPrecondition naming the setting when it cannot be
// opened (unreachable, refused credentials, a schema newer than this server's).
std::unique_ptr<JobStore> open_job_store(const ServerConfig& config);

}  // namespace a3d::server
