#include "server/job_manager.h"

#include <algorithm>
#include <openssl/rand.h>
#include <spdlog/spdlog.h>

#include "articulate3d/v1/job_state.h"
#include "core/error.h"
#include "server/asset_store.h"
#include "server/error_map.h"

namespace a3d::server {
namespace {

// 128 bits from OpenSSL's CSPRNG: a server-chosen id can be neither guessed nor predicted from
// earlier ones (it is all a read token needs to look a job of its own principal up).
std::string new_job_id() {
  unsigned char bytes[16];
  if (RAND_bytes(bytes, sizeof bytes) != 1) internal_error("job id: OpenSSL RAND_bytes failed");
  std::string id = "j-";
  static const char* kHex = "0123456789abcdef";
  for (unsigned char b : bytes) {
    id += kHex[b >> 4];
    id += kHex[b & 15];
  }
  return id;
}

pb::JobError make_error(ErrorCode code, const std::string& message) {
  return to_job_error(Error(code, message));
}

}  // namespace

bool is_terminal(pb::JobState state) {
  return state == pb::JOB_STATE_SUCCEEDED || state == pb::JOB_STATE_FAILED ||
         state == pb::JOB_STATE_CANCELLED || state == pb::JOB_STATE_INTERRUPTED;
}

int64_t now_unix_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// ---------------------------------------------------------------------------------------------

Job::Job(pb::Job info, pb::JobRequest request, std::string digest, bool heavy, std::string owner)
    : id_(info.id()), kind_(info.kind()), priority_(info.priority()), info_(std::move(info)), request_(std::move(request)), digest_(std::move(digest)),
      heavy_(heavy), owner_(std::move(owner)) {}

pb::Job Job::snapshot() const {
  std::lock_guard lock(mu_);
  return info_;
}

bool Job::wait_events(int64_t after_sequence, std::vector<pb::JobEvent>* out,
                      std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mu_);
  changed_.wait_for(lock, timeout, [&] {
    return info_.last_sequence() > after_sequence || is_terminal(info_.state());
  });
  // events_[i] has sequence i + 1: the log is complete and gap-free in memory.
  for (size_t i = static_cast<size_t>(std::max<int64_t>(after_sequence, 0)); i < events_.size(); ++i)
    out->push_back(events_[i]);
  return is_terminal(info_.state());
}

// ---------------------------------------------------------------------------------------------

class JobManager::Context final : public JobContext {
 public:
  Context(JobManager& manager, Job& job) : manager_(manager), job_(job) {}
  const std::string& job_id() const override { return job_.id(); }
  const CancellationToken& token() const override { return job_.token(); }
  void progress(const ProgressEvent& e, const pb::Image* preview) override {
    pb::JobEvent event;
    pb::Progress* p = event.mutable_progress();
    p->set_stage(e.stage);
    p->set_phase(e.phase);
    p->set_step(e.step);
    p->set_total(e.total);
    p->set_elapsed_s(e.elapsed_s);
    // A stage that plans the whole job (Articulate) reports the job's ETA as a metric; that is the
    // number a client waits on, so it is the event's eta_s.
    const auto job_eta = e.metrics.find("job_eta_s");
    p->set_eta_s(job_eta != e.metrics.end() ? job_eta->second : e.eta_s);
    p->set_message(e.message);
    for (const auto& [k, v] : e.metrics) (*p->mutable_metrics())[k] = v;
    if (preview) *p->mutable_preview() = *preview;
    manager_.metrics_.increment("a3d_stage_steps_total", {{"stage", e.stage}});
    manager_.publish(job_, std::move(event));
  }
  void emit(pb::JobEvent event) override { manager_.publish(job_, std::move(event)); }
  void emit_result_part(pb::JobEvent event) override {
    event.set_payload_in_result(true);
    manager_.publish(job_, std::move(event), /*durable_payload=*/false);
  }

 private:
  JobManager& manager_;
  Job& job_;
};

// ---------------------------------------------------------------------------------------------

JobManager::JobManager(const ServerConfig& config, JobStore& store, const StageRegistry& stages,
                       Metrics& metrics)
    : config_(config), store_(store), shared_(store.shared()), stages_(stages), metrics_(metrics) {
  using T = Metrics::Type;
  metrics_.describe("a3d_queue_depth", T::kGauge,
                    shared_ ? "Jobs waiting for a worker in the whole deployment (shared store), by pool"
                            : "Jobs waiting for a worker, by pool");
  metrics_.describe("a3d_jobs_running", T::kGauge, "Jobs running, by pool");
  metrics_.describe("a3d_jobs_submitted_total", T::kCounter, "Jobs accepted, by kind");
  metrics_.describe("a3d_jobs_finished_total", T::kCounter, "Jobs finished, by kind and state");
  metrics_.describe("a3d_jobs_rejected_total", T::kCounter, "Jobs refused, by reason");
  metrics_.describe("a3d_jobs_in_memory", T::kGauge,
                    "Jobs held in memory: the queued and running ones (finished ones are read from the store)");
  metrics_.describe("a3d_job_duration_seconds", T::kHistogram, "Running time of jobs, by kind");
  metrics_.describe("a3d_job_queue_seconds", T::kHistogram, "Time jobs waited in the queue");
  metrics_.describe("a3d_stage_steps_total", T::kCounter,
                    "Progress steps by stage (rate() of stage=\"rsactrl\" is DDIM steps/s)");
  std::lock_guard lock(mu_);
  update_gauges_locked();
}

JobManager::~JobManager() {
  {
    std::lock_guard lock(mu_);
    accepting_ = false;
    stopping_ = true;
    for (auto& job : running_) job->token_.cancel();
  }
  work_.notify_all();
  janitor_wake_.notify_all();
  lease_wake_.notify_all();
  for (std::thread& t : workers_) t.join();
  if (janitor_.joinable()) janitor_.join();
  if (listener_.joinable()) listener_.join();
  if (lease_keeper_.joinable()) lease_keeper_.join();
}

void JobManager::start() {
  const int64_t now = now_unix_ms();
  const bool requeue = config_.interrupted_policy == "requeue";
  // A shared store's unfinished jobs belong to the deployment (other replicas may be running
  // them): a dead replica's jobs are recovered by their expired leases (lease_loop), not here.
  for (StoredJob& stored : shared_ ? std::vector<StoredJob>{} : store_.unfinished()) {
    std::vector<pb::JobEvent> events = store_.events(stored.info.id(), 0);
    stored.info.set_last_sequence(events.empty() ? 0 : events.back().sequence());
    const Stage* stage = stages_.find(stored.info.kind());
    auto job = std::make_shared<Job>(stored.info, stored.request, stored.request_digest,
                                     stage && stage->heavy(stored.request), stored.owner);
    job->events_ = std::move(events);
    bool requeued = false;
    if (requeue && stage && (!job->heavy() || config_.heavy_slots > 0)) {
      try {
        change_state(*job, pb::JOB_STATE_QUEUED);
        requeued = true;
      } catch (const Error& e) {
        // A full volume: the job cannot be queued again (it could not record its progress).
        spdlog::warn("job={} cannot be re-queued: {}", job->id(), e.what());
      }
    }
    if (requeued) {
      std::lock_guard lock(mu_);
      jobs_[job->id()] = job;
      enqueue_locked(job);
      spdlog::info("job={} re-queued after restart", job->id());
    } else {
      const pb::JobError error = make_error(
          ErrorCode::kUnavailable,
          fmt::format("the server stopped while the job was {}; its partial work is lost",
                      pb::job_state_word(stored.info.state())));
      change_state(*job, pb::JOB_STATE_INTERRUPTED, &error);
      // Read-only start: an ending the store could not take is served from memory, or the
      // store would keep showing the job running.
      if (job->unrecorded_) {
        std::lock_guard lock(mu_);
        jobs_[job->id()] = job;
      }
      spdlog::warn("job={} interrupted by the previous server stop", job->id());
    }
  }
  try {
    expire_now();
  } catch (const Error& e) {
    spdlog::error("expiring old jobs at start-up failed: {}", e.what());
  }
  for (int i = 0; i < config_.heavy_slots; ++i) workers_.emplace_back([this] { worker(true); });
  for (int i = 0; i < config_.light_workers; ++i) workers_.emplace_back([this] { worker(false); });
  if (shared_) {
    listener_ = std::thread([this] { listen_loop(); });
    lease_keeper_ = std::thread([this] { lease_loop(); });
  }
  janitor_ = std::thread([this] { janitor(); });
}

Submission JobManager::submit(const pb::JobRequest& request, const pb::JobOptions& options,
                              std::optional<std::chrono::steady_clock::time_point> deadline,
                              const Caller& caller) {
  // The id is bound to the request without its per-call options, so a client re-sending the
  // same work with another priority or timeout still re-attaches.
  pb::JobRequest canonical = request;
  const pb::JobKind kind = static_cast<pb::JobKind>(canonical.request_case());
  const Stage* stage = stages_.find(kind);
  if (!stage) fail(ErrorCode::kUnavailable, "stage '{}' is not available on this server", stage_name(kind));
  std::string without_options;
  {
    pb::JobRequest copy = canonical;
    const google::protobuf::Reflection* r = copy.GetReflection();
    const google::protobuf::FieldDescriptor* field =
        copy.GetDescriptor()->FindFieldByNumber(static_cast<int>(kind));
    google::protobuf::Message* inner = r->MutableMessage(&copy, field);
    const google::protobuf::FieldDescriptor* opts = inner->GetDescriptor()->FindFieldByName("options");
    if (opts) inner->GetReflection()->ClearField(inner, opts);
    without_options = copy.SerializeAsString();
  }
  const std::string digest = sha256_hex(without_options);

  // An interrupted job (a server stop) is run again under its id when the same request comes
  // back: re-attaching would answer UNAVAILABLE forever to a client that retries.
  bool rerun_interrupted = false;
  if (!options.job_id().empty()) {
    if (auto existing = find_any(options.job_id())) {
      // Another client's id: taken, without saying whose or what it runs.
      if (!caller.sees(existing->owner()))
        fail(ErrorCode::kAlreadyExists, "job id '{}' is taken; choose another id", options.job_id());
      if (existing->digest() != digest)
        fail(ErrorCode::kAlreadyExists,
             "job id '{}' already names a different request; choose another id",
             options.job_id());
      if (existing->snapshot().state() == pb::JOB_STATE_INTERRUPTED) {
        rerun_interrupted = true;
      } else {
        spdlog::info("job={} re-attached", existing->id());
        return {existing, true};
      }
    }
  }

  if (admission_check_) {
    try {
      admission_check_();
    } catch (const Error&) {
      metrics_.increment("a3d_jobs_rejected_total", {{"reason", "quota"}});
      throw;
    }
  }
  const bool heavy = stage->heavy(canonical);
  pb::Job info;
  info.set_id(options.job_id().empty() ? new_job_id() : options.job_id());
  info.set_kind(kind);
  info.set_priority(std::clamp(options.priority(), -10, 10));
  info.set_created_unix_ms(now_unix_ms());
  auto job = std::make_shared<Job>(info, std::move(canonical), digest, heavy, caller.principal);
  if (options.timeout_s() > 0) {
    const auto by_timeout = std::chrono::steady_clock::now() +
                            std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                std::chrono::duration<double>(options.timeout_s()));
    deadline = deadline ? std::min(*deadline, by_timeout) : by_timeout;
  }
  if (deadline) {
    job->token_.set_deadline(*deadline);
    job->deadline_ = deadline;
  }

  if (shared_) return submit_shared(job, rerun_interrupted, caller);
  {
    std::lock_guard lock(mu_);
    if (!accepting_) {
      metrics_.increment("a3d_jobs_rejected_total", {{"reason", "draining"}});
      fail(ErrorCode::kUnavailable, "the server is draining and accepts no new jobs");
    }
    if (heavy && config_.heavy_slots == 0)
      fail(ErrorCode::kUnavailable, "this server has no heavy worker slots (heavy_slots = 0)");
    const int depth = static_cast<int>(heavy_queue_.size() + light_queue_.size());
    if (depth >= config_.max_queue) {
      metrics_.increment("a3d_jobs_rejected_total", {{"reason", "queue_full"}});
      fail(ErrorCode::kResourceExhausted, "the job queue is full ({} jobs); retry in about {:.0f} s",
           depth, std::max(1.0, mean_job_s_ * depth / std::max(1, config_.light_workers + config_.heavy_slots)));
    }
    // A concurrent submit of the same id may have won the race.
    if (jobs_.count(job->id())) {
      auto existing = jobs_[job->id()];
      if (!caller.sees(existing->owner()))
        fail(ErrorCode::kAlreadyExists, "job id '{}' is taken; choose another id", job->id());
      if (existing->digest() != digest)
        fail(ErrorCode::kAlreadyExists, "job id '{}' already names a different request; choose another id",
             job->id());
      return {existing, true};
    }
    // Under mu_, so that of two concurrent re-runs one removes and inserts, the other attaches.
    if (rerun_interrupted && store_.remove_if(job->id(), pb::JOB_STATE_INTERRUPTED))
      spdlog::info("job={} was interrupted; running it again under its id", job->id());
    StoredJob stored{info, job->request(), digest, caller.principal};
    stored.info.set_state(pb::JOB_STATE_QUEUED);
    stored.info.set_last_sequence(1);
    // The first event of every job is its QUEUED state, stored with the record in one
    // transaction: a full disk refuses the job here, before anyone could watch it.
    pb::JobEvent event;
    event.mutable_state()->set_state(pb::JOB_STATE_QUEUED);
    event.set_job_id(job->id());
    event.set_sequence(1);
    event.set_unix_ms(now_unix_ms());
    try {
      store_.insert_with_event(stored, event);
    } catch (const Error& e) {
      metrics_.increment("a3d_jobs_rejected_total", {{"reason", "store"}});
      throw;
    }
    job->info_ = stored.info;
    job->events_.push_back(std::move(event));
    jobs_[job->id()] = job;
    update_gauges_locked();
  }
  metrics_.increment("a3d_jobs_submitted_total", {{"kind", stage_name(kind)}});
  spdlog::info("job={} kind={} priority={} queued{}", job->id(), stage_name(kind), job->priority(),
               heavy ? " (heavy)" : "");
  bool late = false;
  {
    std::lock_guard lock(mu_);
    late = !accepting_;  // a drain began after the checks above: the job must not be queued
    if (!late) enqueue_locked(job);
  }
  if (late) {
    const pb::JobError error =
        make_error(ErrorCode::kUnavailable, "the server was draining before the job started");
    change_state(*job, pb::JOB_STATE_INTERRUPTED, &error);
    std::lock_guard lock(mu_);
    forget_locked(job);
    update_gauges_locked();
    return {job, false};
  }
  return {job, false};
}

void JobManager::enqueue_locked(const std::shared_ptr<Job>& job) {
  job->queued_at_ = std::chrono::steady_clock::now();
  (job->heavy() ? heavy_queue_ : light_queue_)[{job->priority(), next_order_++}] = job;
  update_gauges_locked();
  work_.notify_all();
  if (job->deadline_) janitor_wake_.notify_all();  // it may now be the first deadline due
}

std::optional<std::chrono::steady_clock::time_point> JobManager::next_queued_deadline_locked() const {
  std::optional<std::chrono::steady_clock::time_point> first;
  for (const Queue* q : {&heavy_queue_, &light_queue_})
    for (const auto& [key, job] : *q)
      if (job->deadline_ && (!first || *job->deadline_ < *first)) first = job->deadline_;
  return first;
}

std::vector<std::shared_ptr<Job>> JobManager::take_expired_queued_locked(
    std::chrono::steady_clock::time_point now) {
  std::vector<std::shared_ptr<Job>> expired;
  for (Queue* q : {&heavy_queue_, &light_queue_})
    for (auto it = q->begin(); it != q->end();) {
      if (it->second->deadline_ && *it->second->deadline_ <= now) {
        expired.push_back(it->second);
        it = q->erase(it);
      } else {
        ++it;
      }
    }
  if (!expired.empty()) update_gauges_locked();
  return expired;
}

void JobManager::worker(bool heavy) {
  if (shared_) return shared_worker(heavy);
  Queue& queue = heavy ? heavy_queue_ : light_queue_;
  for (;;) {
    std::shared_ptr<Job> job;
    {
      std::unique_lock lock(mu_);
      work_.wait(lock, [&] { return stopping_ || !queue.empty(); });
      if (stopping_) return;
      job = queue.begin()->second;
      queue.erase(queue.begin());
      running_.insert(job);
      update_gauges_locked();
    }
    run_and_release(job);
  }
}

void JobManager::run_and_release(const std::shared_ptr<Job>& job) {
  try {
    run(job);
  } catch (const std::exception& e) {
    // run() ends every job itself; anything escaping it must not take the process down.
    spdlog::error("job={} worker: unexpected error: {}", job->id(), e.what());
  }
  {
    std::lock_guard lock(mu_);
    running_.erase(job);
    forget_locked(job);
    update_gauges_locked();
  }
  idle_.notify_all();
}

void JobManager::run(const std::shared_ptr<Job>& job) {
  Stage* stage = stages_.find(job->kind());
  const char* kind = stage_name(job->kind());
  const auto started = std::chrono::steady_clock::now();
  metrics_.observe("a3d_job_queue_seconds", {{"kind", kind}},
                   std::chrono::duration<double>(started - job->queued_at_).count());
  pb::JobState final_state = pb::JOB_STATE_SUCCEEDED;
  try {
    job->token().throw_if_cancelled("job (before it started)");
    job->started_at_ = started;
    change_state(*job, pb::JOB_STATE_RUNNING);
    spdlog::info("job={} kind={} running", job->id(), kind);
    Context context(*this, *job);
    const pb::JobResult result = stage->run(job->request(), context);
    const std::string bytes = result.SerializeAsString();
    if (shared_) {
      change_state(*job, pb::JOB_STATE_SUCCEEDED, nullptr, static_cast<int64_t>(bytes.size()),
                   sha256_hex(bytes), &bytes);
    } else {
      const std::string digest = store_.write_result(job->id(), bytes);
      change_state(*job, pb::JOB_STATE_SUCCEEDED, nullptr, static_cast<int64_t>(bytes.size()), digest);
    }
  } catch (const Error& e) {
    bool interrupted;
    {
      std::lock_guard lock(job->mu_);
      interrupted = job->interrupt_requested_;
    }
    if (e.code() == ErrorCode::kCancelled) {
      final_state = interrupted ? pb::JOB_STATE_INTERRUPTED : pb::JOB_STATE_CANCELLED;
      const pb::JobError error =
          interrupted ? make_error(ErrorCode::kUnavailable,
                                   "the server was draining and stopped the job")
                      : make_error(ErrorCode::kCancelled, e.what());
      change_state(*job, final_state, &error);
    } else {
      final_state = pb::JOB_STATE_FAILED;
      const pb::JobError error = to_job_error(e);
      change_state(*job, final_state, &error);
    }
  } catch (const std::exception& e) {
    final_state = pb::JOB_STATE_FAILED;
    const pb::JobError error = make_error(ErrorCode::kInternal, e.what());
    change_state(*job, final_state, &error);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  metrics_.observe("a3d_job_duration_seconds", {{"kind", kind}}, seconds);
  std::lock_guard lock(mu_);
  mean_job_s_ = 0.8 * mean_job_s_ + 0.2 * seconds;
}

namespace {
// The header of an event whose images live in the result (see JobContext::emit_result_part).
pb::JobEvent without_payload(const pb::JobEvent& event) {
  pb::JobEvent header = event;
  if (header.has_view()) {
    pb::RenderedView* view = header.mutable_view();
    for (pb::Image* image : {view->mutable_color(), view->mutable_mask(), view->mutable_depth(),
                             view->mutable_triangle_id(), view->mutable_barycentrics()})
      image->clear_data();
  }
  if (header.has_progress()) header.mutable_progress()->clear_preview();
  return header;
}
}  // namespace

void JobManager::publish(Job& job, pb::JobEvent event, bool durable_payload) {
  std::lock_guard lock(job.mu_);
  event.set_job_id(job.id());
  event.set_sequence(job.info_.last_sequence() + 1);
  event.set_unix_ms(now_unix_ms());
  store_.append_event(durable_payload ? event : without_payload(event));
  job.info_.set_last_sequence(event.sequence());
  job.events_.push_back(std::move(event));
  job.changed_.notify_all();
}

bool JobManager::change_state(Job& job, pb::JobState state, const pb::JobError* error,
                              int64_t result_bytes, const std::string& result_sha256,
                              const std::string* result) {
  pb::JobState recorded_state = state;
  std::optional<pb::JobError> storage_error;
  {
    std::lock_guard lock(job.mu_);
    if (is_terminal(job.info_.state())) return false;  // the first ending wins (cancel vs. finish)
    if (job.remote_) return false;  // another replica runs it (it took the job's lease over)
    const int64_t now = now_unix_ms();
    pb::Job info = job.info_;
    info.set_state(state);
    if (state == pb::JOB_STATE_RUNNING) info.set_started_unix_ms(now);
    if (is_terminal(state)) info.set_finished_unix_ms(now);
    if (error) *info.mutable_error() = *error;
    info.set_result_bytes(result_bytes);
    info.set_result_sha256(result_sha256);
    pb::JobEvent event;
    event.set_job_id(job.id());
    event.set_sequence(info.last_sequence() + 1);
    event.set_unix_ms(now);
    event.mutable_state()->set_state(state);
    if (error) *event.mutable_state()->mutable_error() = *error;
    event.set_result_bytes(result_bytes);
    info.set_last_sequence(event.sequence());
    try {
      if (result && shared_) shared_->finish_with_result(info, event, *result);
      else store_.update_with_event(info, event);
    } catch (const LeaseLost& e) {
      // Another replica recovered the job (this one stalled past its lease): the job's state is
      // that replica's to record. Nothing of this run is stored; from now on the job is followed.
      spdlog::warn("job={} lost its lease; its {} here is dropped: {}", job.id(),
                   pb::job_state_word(state), e.what());
      shared_->release(job.id());
      job.remote_ = true;
      job.changed_.notify_all();
      return false;
    } catch (const Error& e) {
      // A state that cannot be stored is not reached, except an ending: a watcher must learn
      // that the job is over even when the volume is full. Its ending is then a failure that
      // names the storage fault (a success that the store cannot show is not claimed).
      if (!is_terminal(state)) throw;
      storage_error = to_job_error(e);
      if (state == pb::JOB_STATE_SUCCEEDED) {
        recorded_state = pb::JOB_STATE_FAILED;
        info.set_state(recorded_state);
        event.mutable_state()->set_state(recorded_state);
        info.set_result_bytes(0);
        info.clear_result_sha256();
        event.set_result_bytes(0);
      }
      if (!error || state == pb::JOB_STATE_SUCCEEDED) {
        *info.mutable_error() = *storage_error;
        *event.mutable_state()->mutable_error() = *storage_error;
      }
      job.unrecorded_ = true;
    }
    job.info_ = std::move(info);
    job.events_.push_back(std::move(event));
    job.changed_.notify_all();
  }
  if (is_terminal(recorded_state)) {
    metrics_.increment("a3d_jobs_finished_total", {{"kind", stage_name(job.kind())},
                                                   {"state", pb::job_state_word(recorded_state)}});
    const pb::Job info = job.snapshot();
    if (storage_error)
      spdlog::error("job={} {} but the store could not record it: {}", job.id(),
                    pb::job_state_word(recorded_state), storage_error->message());
    else if (info.has_error())
      spdlog::info("job={} {}: {}", job.id(), pb::job_state_word(recorded_state), info.error().message());
    else
      spdlog::info("job={} {} ({} result bytes)", job.id(), pb::job_state_word(recorded_state), result_bytes);
  }
  return true;
}

std::shared_ptr<Job> JobManager::find(const std::string& id, const Caller& caller) {
  std::shared_ptr<Job> job = find_any(id);
  return job && caller.sees(job->owner()) ? job : nullptr;
}

std::shared_ptr<Job> JobManager::find_any(const std::string& id) {
  {
    std::lock_guard lock(mu_);
    if (auto it = jobs_.find(id); it != jobs_.end()) return it->second;
  }
  return load(id);
}

// A finished job is read from the store each time it is asked for and is not kept: memory holds
// only the jobs that are queued or running, whatever the uptime.
std::shared_ptr<Job> JobManager::load(const std::string& id) {
  std::vector<pb::JobEvent> events;
  auto stored = read_consistent(id, 0, &events);
  if (!stored) return nullptr;
  {
    // It may have been submitted (and so be newer in memory) since the look-up in find().
    std::lock_guard lock(mu_);
    if (auto it = jobs_.find(id); it != jobs_.end()) return it->second;
  }
  check_result_file(&stored->info);
  const Stage* stage = stages_.find(stored->info.kind());
  auto job = std::make_shared<Job>(stored->info, stored->request, stored->request_digest,
                                   stage && stage->heavy(stored->request), stored->owner);
  job->events_ = std::move(events);
  // Read together with the record (read_consistent): the log holds what the record counts.
  if (!job->events_.empty()) job->info_.set_last_sequence(job->events_.back().sequence());
  if (shared_ && !is_terminal(stored->info.state())) {
    std::lock_guard lock(mu_);
    return follow_locked(job);
  }
  return job;
}

void JobManager::forget_locked(const std::shared_ptr<Job>& job) {
  {
    std::lock_guard job_lock(job->mu_);
    // An ending the store could not record stays in memory: the store would show it running.
    if (!is_terminal(job->info_.state()) || job->unrecorded_) return;
  }
  if (auto it = jobs_.find(job->id()); it != jobs_.end() && it->second == job) jobs_.erase(it);
}

pb::Job JobManager::snapshot_locked(const Job& job) const {
  pb::Job info = job.snapshot();
  if (info.state() != pb::JOB_STATE_QUEUED) return info;
  // The queue is ordered as the workers take it (priority, then arrival): 1 = next in its pool.
  int position = 0;
  for (const auto& [key, queued] : job.heavy() ? heavy_queue_ : light_queue_) {
    ++position;
    if (queued.get() == &job) {
      info.set_queue_position(position);
      break;
    }
  }
  return info;
}

std::optional<pb::Job> JobManager::info(const std::string& id, const Caller& caller) {
  {
    std::lock_guard lock(mu_);
    if (auto it = jobs_.find(id); it != jobs_.end())
      return caller.sees(it->second->owner()) ? std::optional(snapshot_locked(*it->second)) : std::nullopt;
  }
  auto stored = store_.load(id);
  if (!stored || !caller.sees(stored->owner)) return std::nullopt;
  {
    std::lock_guard lock(mu_);
    if (auto it = jobs_.find(id); it != jobs_.end()) return snapshot_locked(*it->second);
  }
  check_result_file(&stored->info);
  return stored->info;
}

int JobManager::jobs_in_memory() const {
  std::lock_guard lock(mu_);
  return static_cast<int>(jobs_.size());
}

pb::Job JobManager::cancel(const std::string& id, const Caller& caller) {
  std::shared_ptr<Job> job = find(id, caller);
  if (!job) not_found("job '{}' does not exist", id);
  if (shared_) return cancel_shared(job);
  bool was_queued = false;
  {
    std::lock_guard lock(mu_);
    for (Queue* q : {&heavy_queue_, &light_queue_})
      for (auto it = q->begin(); it != q->end(); ++it)
        if (it->second == job) {
          q->erase(it);
          was_queued = true;
          break;
        }
    update_gauges_locked();
  }
  job->token_.cancel();
  if (was_queued) {
    const pb::JobError error = make_error(ErrorCode::kCancelled, "cancelled while queued");
    change_state(*job, pb::JOB_STATE_CANCELLED, &error);
    std::lock_guard lock(mu_);
    forget_locked(job);
    update_gauges_locked();
  }
  spdlog::info("job={} cancel requested", id);
  return job->snapshot();
}

std::vector<pb::Job> JobManager::list(const std::vector<pb::JobState>& states, int limit,
                                      int64_t created_before_ms, const Caller& caller) {
  // In-memory records are newer than the store's only for state; the store has every job.
  std::vector<pb::Job> jobs = store_.list(states, limit, created_before_ms,
                                          caller.admin ? std::nullopt : std::optional(caller.principal));
  std::lock_guard lock(mu_);
  for (pb::Job& j : jobs)
    if (auto it = jobs_.find(j.id()); it != jobs_.end() && !it->second->remote_) j = snapshot_locked(*it->second);
  return jobs;
}

std::string JobManager::result(const pb::Job& info) {
  std::optional<std::string> bytes = store_.read_result(info.id());
  if (!bytes)
    fail_lost_result(info, fmt::format("the result file of job '{}' is missing from the store", info.id()));
  if (!info.result_sha256().empty()) {
    const std::string digest = sha256_hex(*bytes);
    if (digest != info.result_sha256())
      fail_lost_result(info, fmt::format("the result file of job '{}' is corrupt: its sha256 is {}, "
                                         "but {} was stored when it was written",
                                         info.id(), digest, info.result_sha256()));
  } else if (static_cast<int64_t>(bytes->size()) != info.result_bytes()) {
    // A job finished before digests were stored: its size is all there is to check.
    fail_lost_result(info, fmt::format("the result file of job '{}' is corrupt: {} bytes, but {} "
                                       "were written", info.id(), bytes->size(), info.result_bytes()));
  }
  return std::move(*bytes);
}

bool JobManager::check_result_file(pb::Job* info) {
  if (info->state() != pb::JOB_STATE_SUCCEEDED) return true;
  const int64_t size = store_.result_size(info->id());
  if (size == info->result_bytes()) return true;
  try {
    fail_lost_result(*info, size < 0 ? fmt::format("the result file of job '{}' is missing from the store", info->id())
                                     : fmt::format("the result file of job '{}' is corrupt: {} bytes, but {} were written",
                                                   info->id(), size, info->result_bytes()));
  } catch (const Error&) {
  }
  if (auto stored = store_.load(info->id())) *info = stored->info;
  return false;
}

void JobManager::fail_lost_result(const pb::Job& info, const std::string& message) {
  // The job's own state says so from now on, for GetJob, WatchJob and ListJobs alike: a client
  // must run it again rather than trust (or keep retrying) a result that is gone.
  const pb::JobError error = make_error(ErrorCode::kFailedPrecondition, message + "; run the job again");
  pb::Job failed = info;
  failed.set_state(pb::JOB_STATE_FAILED);
  *failed.mutable_error() = error;
  failed.set_result_bytes(0);
  failed.clear_result_sha256();
  // The SUCCEEDED event is replaced rather than followed: a client stops at the first ending.
  pb::JobEvent event;
  event.set_job_id(info.id());
  event.set_sequence(info.last_sequence());
  event.set_unix_ms(now_unix_ms());
  event.mutable_state()->set_state(pb::JOB_STATE_FAILED);
  *event.mutable_state()->mutable_error() = error;
  try {
    store_.replace_ending(failed, event);
    spdlog::error("job={} marked failed: {}", info.id(), message);
  } catch (const Error& e) {
    // The store cannot be written; the caller gets the error below all the same.
    spdlog::warn("job={} {}; marking it failed did not succeed: {}", info.id(), message, e.what());
  }
  throw Error(ErrorCode::kFailedPrecondition, error.message());
}

void JobManager::drain(std::chrono::milliseconds grace) {
  std::vector<std::shared_ptr<Job>> queued;
  {
    std::lock_guard lock(mu_);
    if (!accepting_ && stopping_) return;
    accepting_ = false;
    // (A shared store's queued jobs are the deployment's: they wait for the other replicas.)
    for (Queue* q : {&heavy_queue_, &light_queue_}) {
      for (auto& [key, job] : *q) queued.push_back(job);
      q->clear();
    }
    update_gauges_locked();
  }
  // A warning only when the drain costs work: an idle server's stop is routine.
  const int running_now = running();
  spdlog::log(queued.empty() && running_now == 0 ? spdlog::level::info : spdlog::level::warn,
              "draining: {} queued jobs interrupted, waiting up to {} ms for {} running", queued.size(),
              grace.count(), running_now);
  for (auto& job : queued) {
    const pb::JobError error =
        make_error(ErrorCode::kUnavailable, "the server was draining before the job started");
    change_state(*job, pb::JOB_STATE_INTERRUPTED, &error);
    std::lock_guard lock(mu_);
    forget_locked(job);
  }
  std::unique_lock lock(mu_);
  if (!idle_.wait_for(lock, grace, [&] { return running_.empty(); })) {
    for (auto& job : running_) {
      {
        std::lock_guard job_lock(job->mu_);
        job->interrupt_requested_ = true;
      }
      job->token_.cancel();
    }
    // Stages check the token at every step boundary; give them a bounded time to notice.
    idle_.wait_for(lock, std::chrono::seconds(30), [&] { return running_.empty(); });
  }
  stopping_ = true;
  work_.notify_all();
  janitor_wake_.notify_all();
}

bool JobManager::draining() const {
  std::lock_guard lock(mu_);
  return !accepting_;
}

int JobManager::queue_depth() const {
  if (shared_) return deployment_depth_.load();
  std::lock_guard lock(mu_);
  return static_cast<int>(heavy_queue_.size() + light_queue_.size());
}

int JobManager::running() const {
  std::lock_guard lock(mu_);
  return static_cast<int>(running_.size());
}

double JobManager::retry_after_s() const {
  std::lock_guard lock(mu_);
  const double depth = shared_ ? deployment_depth_.load()
                               : static_cast<double>(heavy_queue_.size() + light_queue_.size());
  return std::max(1.0, mean_job_s_ * depth / std::max(1, config_.light_workers + config_.heavy_slots));
}

void JobManager::update_gauges_locked() {
  // A shared queue's depth is the deployment's, counted by lease_loop.
  if (!shared_) {
    metrics_.set("a3d_queue_depth", {{"pool", "heavy"}}, static_cast<double>(heavy_queue_.size()));
    metrics_.set("a3d_queue_depth", {{"pool", "light"}}, static_cast<double>(light_queue_.size()));
  }
  int heavy = 0;
  for (const auto& job : running_) heavy += job->heavy();
  metrics_.set("a3d_jobs_running", {{"pool", "heavy"}}, heavy);
  metrics_.set("a3d_jobs_running", {{"pool", "light"}}, static_cast<double>(running_.size() - heavy));
  metrics_.set("a3d_jobs_in_memory", {}, static_cast<double>(jobs_.size()));
}

int JobManager::expire_now() {
  const int64_t cutoff = now_unix_ms() - static_cast<int64_t>(config_.result_ttl_s * 1000);
  const int removed = store_.expire(cutoff, config_.max_jobs_kept);
  if (removed > 0) {
    std::lock_guard lock(mu_);
    for (auto it = jobs_.begin(); it != jobs_.end();) {
      if (!store_.load(it->first)) it = jobs_.erase(it);
      else ++it;
    }
    spdlog::info("expired {} finished jobs", removed);
  }
  return removed;
}

// Expires old finished jobs every few minutes, and fails queued jobs as their deadlines pass, so
// that a timeout bounds the wait in the queue as well as the run.
void JobManager::janitor() {
  using Clock = std::chrono::steady_clock;
  constexpr auto kExpiryPeriod = std::chrono::minutes(5);
  auto next_expiry = Clock::now() + kExpiryPeriod;
  std::unique_lock lock(mu_);
  while (!stopping_) {
    auto wake = next_expiry;
    if (auto deadline = next_queued_deadline_locked()) wake = std::min(wake, *deadline);
    janitor_wake_.wait_until(lock, wake);
    if (stopping_) break;
    const auto now = Clock::now();
    std::vector<std::shared_ptr<Job>> expired = take_expired_queued_locked(now);
    const bool expire_store = now >= next_expiry;
    if (expire_store) next_expiry = now + kExpiryPeriod;
    lock.unlock();
    for (const auto& job : expired) {
      job->token_.cancel();
      const double waited = std::chrono::duration<double>(now - job->queued_at_).count();
      const pb::JobError error = make_error(
          ErrorCode::kDeadlineExceeded,
          fmt::format("the job's deadline passed while it waited in the queue ({:.1f} s)", waited));
      change_state(*job, pb::JOB_STATE_FAILED, &error);
    }
    if (expire_store) {
      try {
        expire_now();
      } catch (const std::exception& e) {
        spdlog::error("expiring old jobs failed: {}", e.what());
      }
    }
    lock.lock();
    for (const auto& job : expired) forget_locked(job);
    if (!expired.empty()) update_gauges_locked();
  }
}

}  // namespace a3d::server
