// What a job store shared by several replicas adds to the JobStore contract: one queue for the
// whole deployment, leases on running jobs, and wake-ups across replicas. The PostgreSQL store
// implements it; the embedded SQLite store does not (its queue is the process's own).
//
// Leases: a claimed job carries a lease token that the claiming replica renews. While this
// replica holds a job's lease, every write the store makes for that job (its events, its state,
// its result) checks the token in the same statement or transaction, so a replica that lost the
// lease (it stalled, and another replica recovered the job) can no longer write anything for it:
// those writes throw LeaseLost, and a result is recorded exactly once.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "server/job_store.h"

namespace a3d::server {

struct ClaimedJob {
  StoredJob job;
  std::vector<pb::JobEvent> events;  // its log so far (the QUEUED events, and any earlier run's)
};

// A wake-up from another replica (or this one): PostgreSQL LISTEN/NOTIFY.
struct Notice {
  enum class Kind {
    kQueue,   // a job was queued (job_id "heavy" or "light": the pool)
    kEvent,   // a job has a new or replaced event
    kCancel,  // a cancel was requested for a running job
    kResync,  // the listening connection was re-established: notices may have been missed
  };
  Kind kind;
  std::string job_id;
};

// How a recovered job left its dead replica.
struct Recovered {
  std::string job_id;
  pb::JobState state;  // QUEUED (requeued) or INTERRUPTED
};

class SharedQueue {
 public:
  virtual ~SharedQueue() = default;

  // This replica's name in leases (host, process id and a random part).
  virtual const std::string& replica() const = 0;

  // Stores a new queued job with its first event when the deployment's queue (both pools)
  // holds fewer than `max_queue` jobs. Returns the depth it found; `*accepted` says whether the
  // job was stored. Wakes idle workers on every replica.
  virtual int enqueue(const StoredJob& job, const pb::JobEvent& event, bool heavy, int max_queue,
                      bool* accepted) = 0;
  // Queued jobs of the whole deployment, by pool.
  virtual int queue_depth(bool heavy) const = 0;
  // Takes the next queued job of the pool (highest priority first, then first come) with a lease
  // of `lease`; nullopt when the pool's queue is empty. Replicas that claim at once never get the
  // same job (FOR UPDATE SKIP LOCKED).
  virtual std::optional<ClaimedJob> claim(bool heavy, std::chrono::milliseconds lease) = 0;
  // Extends every lease this replica holds; returns the jobs whose lease was found gone.
  virtual std::vector<std::string> renew(std::chrono::milliseconds lease) = 0;
  // Forgets the lease of a job this replica stops running without an ending of its own.
  virtual void release(const std::string& id) = 0;
  // Running jobs whose lease expired (their replica died or stalled): requeued, or ended
  // INTERRUPTED with `error`, each with its event, in one transaction per batch.
  virtual std::vector<Recovered> recover_expired(bool requeue, const pb::JobError& error) = 0;
  // Ends a job that is still queued as CANCELLED (with its event); nullopt when a replica has
  // claimed it meanwhile (then request_cancel reaches it).
  virtual std::optional<pb::Job> cancel_queued(const std::string& id, const pb::JobError& error) = 0;
  // Asks the replica running the job to cancel it (a kCancel notice there).
  virtual void request_cancel(const std::string& id) = 0;
  // Waits up to `timeout` for notices; one thread at a time.
  virtual std::vector<Notice> wait_notices(std::chrono::milliseconds timeout) = 0;
  // Stores the result and the job's succeeded state (`info` carries the result's size and
  // digest) with its event in one transaction that checks the lease. Throws LeaseLost (nothing
  // written) when the lease is gone.
  virtual void finish_with_result(const pb::Job& info, const pb::JobEvent& event,
                                         const std::string& bytes) = 0;
};

}  // namespace a3d::server
