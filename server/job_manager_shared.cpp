// The JobManager's side of a shared store (PostgreSQL): the deployment's queue instead of the
// process's own, jobs followed through notices from other replicas, cross-replica cancels,
// lease renewal and the recovery of jobs whose replica died.
#include <algorithm>
#include <set>

#include <spdlog/spdlog.h>

#include "articulate3d/v1/job_state.h"
#include "core/error.h"
#include "server/asset_store.h"
#include "server/error_map.h"
#include "server/job_manager.h"

namespace a3d::server {
namespace {

// Idle workers claim when a queue notice comes, and at least this often (a notice lost while
// the listening connection reconnects costs at most this much latency).
constexpr auto kClaimPoll = std::chrono::seconds(2);
// Followed jobs are re-read this often even without notices, for the same reason.
constexpr auto kFollowSweep = std::chrono::seconds(5);

pb::JobError make_error(ErrorCode code, const std::string& message) {
  return to_job_error(Error(code, message));
}

// options.timeout_s of the stage request inside `request` (every stage request has `options`).
double timeout_of(const pb::JobRequest& request) {
  const google::protobuf::FieldDescriptor* which =
      request.GetDescriptor()->FindFieldByNumber(static_cast<int>(request.request_case()));
  if (!which || which->type() != google::protobuf::FieldDescriptor::TYPE_MESSAGE) return 0;
  const google::protobuf::Message& inner = request.GetReflection()->GetMessage(request, which);
  const google::protobuf::FieldDescriptor* options = inner.GetDescriptor()->FindFieldByName("options");
  if (!options || options->type() != google::protobuf::FieldDescriptor::TYPE_MESSAGE) return 0;
  return static_cast<const pb::JobOptions&>(inner.GetReflection()->GetMessage(inner, options)).timeout_s();
}

}  // namespace

Submission JobManager::submit_shared(const std::shared_ptr<Job>& job, bool rerun_interrupted,
                                     const Caller& caller) {
  {
    std::lock_guard lock(mu_);
    if (!accepting_) {
      metrics_.increment("a3d_jobs_rejected_total", {{"reason", "draining"}});
      fail(ErrorCode::kUnavailable, "the server is draining and accepts no new jobs");
    }
    if (job->heavy() && config_.heavy_slots == 0)
      fail(ErrorCode::kUnavailable, "this server has no heavy worker slots (heavy_slots = 0)");
    if (auto it = jobs_.find(job->id()); it != jobs_.end()) {
      const auto& existing = it->second;
      if (!caller.sees(existing->owner()))
        fail(ErrorCode::kFailedPrecondition, "job id '{}' is taken; choose another id", job->id());
      if (existing->digest() != job->digest())
        fail(ErrorCode::kFailedPrecondition, "job id '{}' already names a different request", job->id());
      return {existing, true};
    }
  }
  if (rerun_interrupted && store_.remove_if(job->id(), pb::JOB_STATE_INTERRUPTED))
    spdlog::info("job={} was interrupted; running it again under its id", job->id());
  StoredJob stored{job->snapshot(), job->request(), job->digest(), caller.principal};
  stored.info.set_state(pb::JOB_STATE_QUEUED);
  stored.info.set_last_sequence(1);
  pb::JobEvent event;
  event.mutable_state()->set_state(pb::JOB_STATE_QUEUED);
  event.set_job_id(job->id());
  event.set_sequence(1);
  event.set_unix_ms(now_unix_ms());
  bool accepted = false;
  int depth = 0;
  try {
    depth = shared_->enqueue(stored, event, job->heavy(), config_.max_queue, &accepted);
  } catch (const Error& e) {
    metrics_.increment("a3d_jobs_rejected_total", {{"reason", "store"}});
    if (e.code() == ErrorCode::kFailedPrecondition)  // another replica stored this id just now
      fail(ErrorCode::kFailedPrecondition, "job id '{}' is taken; choose another id", job->id());
    throw;
  }
  if (!accepted) {
    metrics_.increment("a3d_jobs_rejected_total", {{"reason", "queue_full"}});
    deployment_depth_ = depth;
    fail(ErrorCode::kResourceExhausted,
         "the job queue of the deployment is full ({} jobs); retry in about {:.0f} s", depth,
         retry_after_s());
  }
  {
    std::lock_guard lock(mu_);
    {
      std::lock_guard job_lock(job->mu_);
      job->info_ = stored.info;
      job->events_.push_back(std::move(event));
      job->remote_ = true;  // whichever replica claims it runs it; until then it is followed
    }
    jobs_[job->id()] = job;
    ++queue_generation_;
    update_gauges_locked();
  }
  work_.notify_all();
  metrics_.increment("a3d_jobs_submitted_total", {{"kind", stage_name(job->kind())}});
  spdlog::info("job={} kind={} priority={} queued in the shared queue{}", job->id(),
               stage_name(job->kind()), job->priority(), job->heavy() ? " (heavy)" : "");
  return {job, false};
}

void JobManager::shared_worker(bool heavy) {
  const auto lease = std::chrono::milliseconds(static_cast<int64_t>(config_.lease_s * 1000));
  for (;;) {
    uint64_t generation = 0;
    {
      std::lock_guard lock(mu_);
      if (stopping_) return;
      generation = queue_generation_;
    }
    std::optional<ClaimedJob> claimed;
    bool can_claim = false;
    {
      std::lock_guard lock(mu_);
      can_claim = accepting_;  // a draining replica leaves the queue to the others
    }
    if (can_claim) {
      try {
        claimed = shared_->claim(heavy, lease);
      } catch (const Error& e) {
        spdlog::warn("claiming a {} job failed: {}", heavy ? "heavy" : "light", e.what());
      }
    }
    if (!claimed) {
      std::unique_lock lock(mu_);
      work_.wait_for(lock, kClaimPoll, [&] { return stopping_ || queue_generation_ != generation; });
      continue;
    }
    std::shared_ptr<Job> job = adopt(std::move(*claimed), heavy);
    spdlog::info("job={} claimed from the shared queue", job->id());
    run_and_release(job);
  }
}

std::shared_ptr<Job> JobManager::adopt(ClaimedJob claimed, bool heavy) {
  const StoredJob& stored = claimed.job;
  std::lock_guard lock(mu_);
  std::shared_ptr<Job> job;
  bool fresh = false;
  if (auto it = jobs_.find(stored.info.id()); it != jobs_.end()) {
    job = it->second;  // submitted (its deadline is set) or watched here: watchers keep their object
  } else {
    job = std::make_shared<Job>(stored.info, stored.request, stored.request_digest, heavy, stored.owner);
    jobs_[stored.info.id()] = job;
    fresh = true;
  }
  {
    std::lock_guard job_lock(job->mu_);
    job->remote_ = false;
    job->info_ = stored.info;
    job->events_ = std::move(claimed.events);
    job->info_.set_last_sequence(job->events_.empty() ? 0 : job->events_.back().sequence());
    const int64_t waited_ms = std::max<int64_t>(0, now_unix_ms() - stored.info.created_unix_ms());
    job->queued_at_ = std::chrono::steady_clock::now() - std::chrono::milliseconds(waited_ms);
    // options.timeout_s counts from submission, wherever the job was submitted.
    if (const double timeout_s = timeout_of(stored.request); fresh && timeout_s > 0) {
      const auto left = std::chrono::milliseconds(
          std::max<int64_t>(0, static_cast<int64_t>(timeout_s * 1000) - waited_ms));
      job->token_.set_deadline(std::chrono::steady_clock::now() + left);
    }
  }
  running_.insert(job);
  update_gauges_locked();
  return job;
}

pb::Job JobManager::cancel_shared(const std::shared_ptr<Job>& job) {
  bool here = false;
  {
    std::lock_guard lock(mu_);
    here = running_.count(job) > 0;
  }
  if (here) {
    job->token_.cancel();
    spdlog::info("job={} cancel requested", job->id());
    return job->snapshot();
  }
  const pb::JobError error = make_error(ErrorCode::kCancelled, "cancelled while queued");
  if (std::optional<pb::Job> cancelled = shared_->cancel_queued(job->id(), error)) {
    spdlog::info("job={} cancelled while queued", job->id());
    refresh(job);
    metrics_.increment("a3d_jobs_finished_total", {{"kind", stage_name(job->kind())}, {"state", "cancelled"}});
    return *cancelled;
  }
  // Claimed by a replica (perhaps another one): its listener cancels it at its next step.
  shared_->request_cancel(job->id());
  spdlog::info("job={} cancel requested from the replica running it", job->id());
  auto stored = store_.load(job->id());
  return stored ? stored->info : job->snapshot();
}

std::shared_ptr<Job> JobManager::follow_locked(std::shared_ptr<Job> job) {
  auto [it, inserted] = jobs_.emplace(job->id(), job);
  if (inserted) {
    std::lock_guard job_lock(job->mu_);
    job->remote_ = true;
    update_gauges_locked();
  }
  return it->second;
}

void JobManager::refresh(const std::shared_ptr<Job>& job) {
  int64_t after = 0;
  {
    std::lock_guard lock(job->mu_);
    if (!job->remote_) return;
    after = job->info_.last_sequence();
  }
  std::optional<StoredJob> stored;
  std::vector<pb::JobEvent> events;
  try {
    stored = read_consistent(job->id(), after, &events);
  } catch (const Error& e) {
    spdlog::warn("job={} cannot be read from the shared store: {}", job->id(), e.what());
    return;
  }
  bool ended = false;
  {
    std::lock_guard lock(job->mu_);
    if (!job->remote_) return;  // claimed here meanwhile: its log is written here now
    for (pb::JobEvent& e : events)
      if (e.sequence() == static_cast<int64_t>(job->events_.size()) + 1) job->events_.push_back(std::move(e));
    if (stored) {
      job->info_ = stored->info;
    } else {
      // Expired away (or removed to be run again): what was seen is what there is.
      pb::JobError gone = make_error(ErrorCode::kNotFound, "the job was removed from the store");
      if (!is_terminal(job->info_.state())) {
        job->info_.set_state(pb::JOB_STATE_INTERRUPTED);
        *job->info_.mutable_error() = gone;
      }
    }
    job->info_.set_last_sequence(static_cast<int64_t>(job->events_.size()));
    ended = is_terminal(job->info_.state());
    job->changed_.notify_all();
  }
  if (ended) {
    std::lock_guard lock(mu_);
    forget_locked(job);
    update_gauges_locked();
  }
}

std::optional<StoredJob> JobManager::read_consistent(const std::string& id, int64_t after_sequence,
                                                      std::vector<pb::JobEvent>* events) const {
  // The record first, then the events: a state change and its event are committed together, so
  // events read second include the record's. Progress events do not touch the record, but a
  // state event newer than the record means its state changed in between: read it again (and
  // the events after it), a bounded number of times (a job has few state changes).
  std::optional<StoredJob> stored = store_.load(id);
  *events = store_.events(id, after_sequence);
  for (int round = 0; stored && round < 8; ++round) {
    int64_t last_state = 0;
    for (const pb::JobEvent& e : *events)
      if (e.has_state()) last_state = std::max(last_state, e.sequence());
    if (last_state <= stored->info.last_sequence()) break;
    stored = store_.load(id);
    const int64_t read = events->empty() ? after_sequence : events->back().sequence();
    for (pb::JobEvent& e : store_.events(id, read)) events->push_back(std::move(e));
  }
  return stored;
}

void JobManager::listen_loop() {
  auto next_sweep = std::chrono::steady_clock::now() + kFollowSweep;
  for (;;) {
    {
      std::lock_guard lock(mu_);
      if (stopping_) return;
    }
    const std::vector<Notice> notices = shared_->wait_notices(std::chrono::milliseconds(500));
    bool queued = false, sweep = false;
    std::set<std::string> changed;
    for (const Notice& n : notices) {
      switch (n.kind) {
        case Notice::Kind::kQueue: queued = true; break;
        case Notice::Kind::kEvent: changed.insert(n.job_id); break;
        case Notice::Kind::kResync: queued = sweep = true; break;
        case Notice::Kind::kCancel: {
          std::shared_ptr<Job> job;
          {
            std::lock_guard lock(mu_);
            if (auto it = jobs_.find(n.job_id); it != jobs_.end() && running_.count(it->second)) job = it->second;
          }
          if (job) {
            spdlog::info("job={} cancelled from another replica", job->id());
            job->token_.cancel();
          }
          break;
        }
      }
    }
    if (queued) {
      {
        std::lock_guard lock(mu_);
        ++queue_generation_;
      }
      work_.notify_all();
    }
    const auto now = std::chrono::steady_clock::now();
    if (now >= next_sweep) {
      sweep = true;
      next_sweep = now + kFollowSweep;
    }
    std::vector<std::shared_ptr<Job>> followed;
    {
      std::lock_guard lock(mu_);
      for (const auto& [id, job] : jobs_) {
        std::lock_guard job_lock(job->mu_);
        if (job->remote_ && (sweep || changed.count(id))) followed.push_back(job);
      }
    }
    for (const auto& job : followed) refresh(job);
  }
}

void JobManager::lease_loop() {
  const auto lease = std::chrono::milliseconds(static_cast<int64_t>(config_.lease_s * 1000));
  const auto renew_every = lease / 3;
  const bool requeue = config_.interrupted_policy == "requeue";
  const pb::JobError error = make_error(
      ErrorCode::kUnavailable,
      "the replica running the job stopped renewing its lease (it died or lost the database); "
      "its partial work is lost");
  auto next_recovery = std::chrono::steady_clock::now();
  std::unique_lock lock(mu_);
  while (!stopping_) {
    lock.unlock();
    try {
      for (const std::string& id : shared_->renew(lease)) {
        std::shared_ptr<Job> job;
        {
          std::lock_guard guard(mu_);
          if (auto it = jobs_.find(id); it != jobs_.end()) job = it->second;
        }
        spdlog::warn("job={} lost its lease (another replica may have taken it over); stopping it here", id);
        if (job) job->token_.cancel();
      }
    } catch (const Error& e) {
      spdlog::warn("renewing leases failed: {}", e.what());
    }
    if (std::chrono::steady_clock::now() >= next_recovery) {
      next_recovery = std::chrono::steady_clock::now() + lease / 2;
      try {
        for (const Recovered& r : shared_->recover_expired(requeue, error)) {
          spdlog::warn("job={} recovered from a replica whose lease expired: {}", r.job_id,
                       pb::job_state_word(r.state));
        }
        const int heavy = shared_->queue_depth(true);
        const int light = shared_->queue_depth(false);
        deployment_depth_ = heavy + light;
        metrics_.set("a3d_queue_depth", {{"pool", "heavy"}}, heavy);
        metrics_.set("a3d_queue_depth", {{"pool", "light"}}, light);
      } catch (const Error& e) {
        spdlog::warn("recovering expired leases failed: {}", e.what());
      }
    }
    lock.lock();
    lease_wake_.wait_for(lock, renew_every, [&] { return stopping_; });
  }
}

}  // namespace a3d::server
