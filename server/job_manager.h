// Jobs: the bounded queue, the scheduler that owns the cores (heavy worker slots for diffusion,
// a separate light pool for render / keypoints / solve), each job's ordered event log, its
// cancellation, deadlines, and graceful drain. Every state change and event is written to the
// JobStore before anyone can see it, so a watcher never sees an event that a restart would lose.
#pragma once

#include <chrono>
#include <atomic>
#include <condition_variable>
#include <functional>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"
#include "core/progress.h"
#include "server/auth.h"
#include "server/config.h"
#include "server/job_store.h"
#include "server/metrics.h"
#include "server/shared_queue.h"
#include "server/stage.h"

namespace a3d::server {

namespace pb = articulate3d::v1;

bool is_terminal(pb::JobState state);
int64_t now_unix_ms();

class Job {
 public:
  Job(pb::Job info, pb::JobRequest request, std::string digest, bool heavy, std::string owner);

  // A copy of its own: info_ is replaced whole (under mu_) as the job changes, and callers read
  // the id without the lock.
  const std::string& id() const { return id_; }
  pb::JobKind kind() const { return kind_; }
  int priority() const { return priority_; }
  bool heavy() const { return heavy_; }
  const pb::JobRequest& request() const { return request_; }
  const std::string& digest() const { return digest_; }
  const std::string& owner() const { return owner_; }
  const CancellationToken& token() const { return token_; }

  pb::Job snapshot() const;
  // Waits up to `timeout` for events after `after_sequence`; appends them to `out` in order.
  // Returns true once the job is finished and `out` holds its last event.
  bool wait_events(int64_t after_sequence, std::vector<pb::JobEvent>* out,
                   std::chrono::milliseconds timeout) const;

 private:
  friend class JobManager;
  const std::string id_;
  const pb::JobKind kind_;
  const int priority_;
  pb::Job info_;  // guarded by mu_ (id, kind and priority never change)
  const pb::JobRequest request_;
  const std::string digest_;
  const bool heavy_;
  const std::string owner_;
  CancellationToken token_;
  std::vector<pb::JobEvent> events_;
  bool interrupt_requested_ = false;  // drain: a cancel that ends as INTERRUPTED
  bool unrecorded_ = false;           // its ending could not be stored (the volume was full)
  // Shared store: the job runs on another replica or waits in the deployment's queue; its log
  // and record are read from the store as notices say they changed (JobManager::refresh).
  bool remote_ = false;
  std::chrono::steady_clock::time_point queued_at_;
  std::optional<std::chrono::steady_clock::time_point> deadline_;  // set before it is queued
  std::chrono::steady_clock::time_point started_at_;
  mutable std::mutex mu_;
  mutable std::condition_variable changed_;
};

struct Submission {
  std::shared_ptr<Job> job;
  bool attached = false;  // true: the id named an existing job with the same request
};

class JobManager {
 public:
  JobManager(const ServerConfig& config, JobStore& store, const StageRegistry& stages,
             Metrics& metrics);
  ~JobManager();
  JobManager(const JobManager&) = delete;
  JobManager& operator=(const JobManager&) = delete;

  // Marks (or re-queues, by policy) the jobs a previous process left unfinished, expires old
  // ones, and starts the workers.
  void start();

  // Queues `request` as a new job, or re-attaches when options.job_id names a job with the same
  // request. Throws a3d::Error: kResourceExhausted (queue full), kUnavailable (draining, or no
  // worker for heavy jobs), kFailedPrecondition (the id names a different request).
  // The job belongs to `caller`; an id that names another principal's job is "taken".
  Submission submit(const pb::JobRequest& request, const pb::JobOptions& options,
                    std::optional<std::chrono::steady_clock::time_point> deadline,
                    const Caller& caller = {});

  // Look-ups answer as if the job did not exist when `caller` may not see it (Caller::sees).
  std::shared_ptr<Job> find(const std::string& id, const Caller& caller);  // nullptr if unknown
  std::optional<pb::Job> info(const std::string& id, const Caller& caller);  // no event log
  pb::Job cancel(const std::string& id, const Caller& caller);              // throws kNotFound
  std::vector<pb::Job> list(const std::vector<pb::JobState>& states, int limit,
                            int64_t created_before_ms, const Caller& caller);
  // The serialized JobResult of a succeeded job, checked against the digest stored when it was
  // written. A missing or altered file marks the job FAILED and throws kFailedPrecondition.
  std::string result(const pb::Job& info);

  // Stops accepting jobs, interrupts the queued ones, lets running ones finish for `grace`, then
  // interrupts those too and stops the workers.
  void drain(std::chrono::milliseconds grace);
  bool draining() const;

  const JobStore& store() const { return store_; }
  // True when replicas share the store's queue (PostgreSQL).
  bool shared() const { return shared_ != nullptr; }
  // Called for every new job (not a re-attach) before it is stored; it throws to refuse it.
  // Set before start().
  void set_admission_check(std::function<void()> check) { admission_check_ = std::move(check); }
  int queue_depth() const;
  int jobs_in_memory() const;
  int running() const;
  double retry_after_s() const;  // a hint for clients refused with RESOURCE_EXHAUSTED
  int expire_now();

 private:
  class Context;
  struct QueueKey {
    int priority;
    uint64_t order;
    bool operator<(const QueueKey& o) const {
      return priority != o.priority ? priority > o.priority : order < o.order;
    }
  };
  using Queue = std::map<QueueKey, std::shared_ptr<Job>>;

  void worker(bool heavy);
  // Shared store: claims the pool's next job of the deployment, waiting for queue notices.
  void shared_worker(bool heavy);
  // The local object of a claimed job (the one this replica follows, or a new one).
  std::shared_ptr<Job> adopt(ClaimedJob claimed, bool heavy);
  Submission submit_shared(const std::shared_ptr<Job>& job, bool rerun_interrupted,
                           const Caller& caller);
  pb::Job cancel_shared(const std::shared_ptr<Job>& job);
  // Reads a followed job's new events and record from the store; forgets it once it ended.
  void refresh(const std::shared_ptr<Job>& job);
  // Reads a job's record and its events after `after_sequence` so that they agree: the record
  // is at least as new as every state event read, and the events hold the record's last state
  // event (a watcher never sees an ending the record does not have, nor the reverse).
  std::optional<StoredJob> read_consistent(const std::string& id, int64_t after_sequence,
                                           std::vector<pb::JobEvent>* events) const;
  // Registers an unfinished job read from the shared store, so that notices keep it current.
  std::shared_ptr<Job> follow_locked(std::shared_ptr<Job> job);
  void listen_loop();  // notices: queue wake-ups, events of followed jobs, cancels
  void lease_loop();   // renews this replica's leases, recovers expired ones, queue gauges
  void run(const std::shared_ptr<Job>& job);
  // run(), then the job leaves the running set and the job table, and drain() is told.
  void run_and_release(const std::shared_ptr<Job>& job);
  void enqueue_locked(const std::shared_ptr<Job>& job);
  // Appends one event to the job's log: numbered, stored, then visible to watchers.
  // `durable_payload` false: the store gets the event without its images (they are in the result).
  void publish(Job& job, pb::JobEvent event, bool durable_payload = true);
  // Stores, then shows, a state change. A non-terminal change that cannot be stored throws; an
  // ending is always shown (see the .cpp). False if the job had already ended.
  // `result`: a shared store stores it with the SUCCEEDED state in one lease-checked transaction.
  bool change_state(Job& job, pb::JobState state, const pb::JobError* error = nullptr,
                    int64_t result_bytes = 0, const std::string& result_sha256 = {},
                    const std::string* result = nullptr);
  // A succeeded job whose result file is missing or of the wrong size is marked FAILED; `info`
  // is updated. Cheap (a stat): it runs on every read of a finished job's record.
  bool check_result_file(pb::Job* info);
  [[noreturn]] void fail_lost_result(const pb::Job& info, const std::string& message);
  // Drops a finished job from memory (the store serves it from now on).
  void forget_locked(const std::shared_ptr<Job>& job);
  std::shared_ptr<Job> find_any(const std::string& id);
  // The job's record with its queue_position filled in (under mu_).
  pb::Job snapshot_locked(const Job& job) const;
  std::shared_ptr<Job> load(const std::string& id);
  void update_gauges_locked();
  std::optional<std::chrono::steady_clock::time_point> next_queued_deadline_locked() const;
  std::vector<std::shared_ptr<Job>> take_expired_queued_locked(std::chrono::steady_clock::time_point now);
  void janitor();

  const ServerConfig& config_;
  JobStore& store_;
  SharedQueue* const shared_;  // nullptr: the queue is this process's own
  const StageRegistry& stages_;
  Metrics& metrics_;
  std::function<void()> admission_check_;

  mutable std::mutex mu_;
  std::condition_variable work_;
  std::condition_variable idle_;
  std::condition_variable janitor_wake_;
  Queue heavy_queue_, light_queue_;
  // The queued and running jobs (at most max_queue + heavy_slots + light_workers), and endings
  // the store could not record.
  std::map<std::string, std::shared_ptr<Job>> jobs_;
  std::set<std::shared_ptr<Job>> running_;
  uint64_t next_order_ = 0;
  bool accepting_ = true;
  bool stopping_ = false;
  double mean_job_s_ = 1.0;  // moving average, for the retry hint
  std::vector<std::thread> workers_;
  std::thread janitor_;
  // Shared store only.
  uint64_t queue_generation_ = 0;         // counts queue notices; guarded by mu_
  std::condition_variable lease_wake_;
  std::atomic<int> deployment_depth_{0};  // both pools, as the lease loop last counted
  std::thread listener_, lease_keeper_;
};

}  // namespace a3d::server
