// The PostgreSQL store's shared queue, leases and notifications (shared_queue.h).
#include <map>
#include <set>
#include <thread>

#include <poll.h>
#include <unistd.h>

#include <libpq-fe.h>
#include <openssl/rand.h>
#include <spdlog/spdlog.h>

#include "server/asset_store.h"
#include "server/job_store_postgres.h"

namespace a3d::server {
namespace {

// pg_advisory_xact_lock key that serialises admissions, so that max_queue holds deployment-wide.
constexpr int64_t kQueueLock = 0x41334a51;  // "A3JQ"

// Recovery takes expired jobs in batches, so that one transaction stays short.
constexpr int kRecoveryBatch = 64;

template <typename Message>
Message parse(const std::string& bytes, const char* what) {
  Message m;
  if (!m.ParseFromString(bytes)) internal_error("job store: corrupt {} record", what);
  return m;
}

std::string random_hex(int bytes) {
  std::vector<unsigned char> raw(static_cast<size_t>(bytes));
  if (RAND_bytes(raw.data(), bytes) != 1) internal_error("replica id: OpenSSL RAND_bytes failed");
  static const char* kHex = "0123456789abcdef";
  std::string out;
  for (unsigned char b : raw) {
    out += kHex[b >> 4];
    out += kHex[b & 15];
  }
  return out;
}

int64_t last_sequence(pg::Connection& c, const std::string& id) {
  return c.exec("SELECT coalesce(max(seq), 0)::bigint FROM a3d_events WHERE job_id = $1",
                pg::Params().text(id), "reading a job's last sequence")
      .int8(0, 0);
}

}  // namespace

std::string PostgresJobStore::make_replica_name() {
  char host[256] = {};
  ::gethostname(host, sizeof host - 1);
  return fmt::format("{}/{}/{}", host, ::getpid(), random_hex(4));
}

std::optional<std::string> PostgresJobStore::lease_of(const std::string& id) const {
  std::lock_guard lock(leases_mu_);
  auto it = leases_.find(id);
  if (it == leases_.end()) return std::nullopt;
  return it->second;
}

void PostgresJobStore::drop_lease(const std::string& id) {
  std::lock_guard lock(leases_mu_);
  leases_.erase(id);
  reported_lost_.erase(id);
}

int PostgresJobStore::enqueue(const StoredJob& job, const pb::JobEvent& event, bool heavy, int max_queue,
                              bool* accepted) {
  int depth = 0;
  *accepted = false;
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      c.exec("SELECT pg_advisory_xact_lock($1)", pg::Params().int8(kQueueLock), "taking the queue lock");
      depth = static_cast<int>(c.exec("SELECT count(*)::bigint FROM a3d_jobs WHERE state = 1", {},
                                      "counting the queue")
                                   .int8(0, 0));
      if (depth >= max_queue) return;
      c.exec("INSERT INTO a3d_jobs (id, state, created_ms, digest, request, info, owner, heavy, priority)"
             " VALUES ($1, $2, $3, $4, $5, $6, $7, $8 = 1, $9)",
             pg::Params()
                 .text(job.info.id())
                 .int8(job.info.state())
                 .int8(job.info.created_unix_ms())
                 .text(job.request_digest)
                 .bytes(job.request.SerializeAsString())
                 .bytes(job.info.SerializeAsString())
                 .text(job.owner)
                 .int8(heavy ? 1 : 0)
                 .int8(job.info.priority()),
             "queueing a job");
      c.exec("INSERT INTO a3d_events (job_id, seq, event) VALUES ($1, $2, $3)",
             pg::Params().text(event.job_id()).int8(event.sequence()).bytes(event.SerializeAsString()),
             "appending an event");
      *accepted = true;
    });
  });
  return depth;
}

int PostgresJobStore::queue_depth(bool heavy) const {
  int depth = 0;
  pool_->with([&](pg::Connection& c) {
    depth = static_cast<int>(c.exec("SELECT count(*)::bigint FROM a3d_jobs WHERE state = 1 AND heavy = ($1 = 1)",
                                    pg::Params().int8(heavy ? 1 : 0), "counting the queue")
                                 .int8(0, 0));
  });
  return depth;
}

std::optional<ClaimedJob> PostgresJobStore::claim(bool heavy, std::chrono::milliseconds lease) {
  std::optional<ClaimedJob> out;
  const std::string token = replica_ + "#" + std::to_string(++claims_);
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      // SKIP LOCKED: a row another replica is claiming right now is passed over, not waited for.
      const pg::Result r = c.exec(
          "UPDATE a3d_jobs SET state = 2, lease_token = $1, lease_replica = $2,"
          " lease_until = clock_timestamp() + $3 * interval '1 millisecond', cancel_requested = false"
          " WHERE id = (SELECT id FROM a3d_jobs WHERE state = 1 AND heavy = ($4 = 1)"
          " ORDER BY priority DESC, queue_order FOR UPDATE SKIP LOCKED LIMIT 1)"
          " RETURNING info, request, digest, owner, id",
          pg::Params().text(token).text(replica_).int8(lease.count()).int8(heavy ? 1 : 0),
          "claiming a queued job");
      if (r.rows() == 0) return;
      ClaimedJob claimed;
      claimed.job.info = parse<pb::Job>(r.bytes(0, 0), "job");
      claimed.job.request = parse<pb::JobRequest>(r.bytes(0, 1), "request");
      claimed.job.request_digest = r.bytes(0, 2);
      claimed.job.owner = r.bytes(0, 3);
      const pg::Result events = c.exec("SELECT event FROM a3d_events WHERE job_id = $1 ORDER BY seq",
                                       pg::Params().text(r.bytes(0, 4)), "reading events");
      for (int i = 0; i < events.rows(); ++i)
        claimed.events.push_back(parse<pb::JobEvent>(events.bytes(i, 0), "event"));
      out = std::move(claimed);
    });
  });
  if (out) {
    std::lock_guard lock(leases_mu_);
    leases_[out->job.info.id()] = token;
    reported_lost_.erase(out->job.info.id());
  }
  return out;
}

std::vector<std::string> PostgresJobStore::renew(std::chrono::milliseconds lease) {
  std::map<std::string, std::string> held;
  {
    std::lock_guard lock(leases_mu_);
    held = leases_;
  }
  std::vector<std::string> lost;
  if (held.empty()) return lost;
  std::set<std::string> renewed;
  write([&] {
    pool_->with([&](pg::Connection& c) {
      const pg::Result r = c.exec(
          "UPDATE a3d_jobs SET lease_until = clock_timestamp() + $1 * interval '1 millisecond'"
          " WHERE lease_replica = $2 AND state = 2 RETURNING id, lease_token",
          pg::Params().int8(lease.count()).text(replica_), "renewing leases");
      for (int i = 0; i < r.rows(); ++i) renewed.insert(r.bytes(i, 0) + "\n" + r.bytes(i, 1));
    });
  });
  for (const auto& [id, token] : held)
    if (!renewed.count(id + "\n" + token)) {
      // It may have ended meanwhile (its ending drops the lease): only a lease still held is
      // lost. The token stays, so that every later write for the job is still checked (and
      // refused) until the job stops here and releases it; each loss is reported once.
      std::lock_guard lock(leases_mu_);
      if (auto it = leases_.find(id); it != leases_.end() && it->second == token &&
          reported_lost_.insert(id).second)
        lost.push_back(id);
    }
  return lost;
}

void PostgresJobStore::release(const std::string& id) { drop_lease(id); }

std::vector<Recovered> PostgresJobStore::recover_expired(bool requeue, const pb::JobError& error) {
  std::vector<Recovered> out;
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      // A running job without a lease (written by something that took none) counts as expired.
      const pg::Result r = c.exec(
          "SELECT id, info FROM a3d_jobs WHERE state = 2 AND (lease_until IS NULL OR lease_until < clock_timestamp())"
          " ORDER BY lease_until NULLS FIRST FOR UPDATE SKIP LOCKED LIMIT $1",
          pg::Params().int8(kRecoveryBatch), "finding expired leases");
      for (int i = 0; i < r.rows(); ++i) {
        const std::string id = r.bytes(i, 0);
        pb::Job info = parse<pb::Job>(r.bytes(i, 1), "job");
        const int64_t now = std::chrono::duration_cast<std::chrono::milliseconds>(
                                std::chrono::system_clock::now().time_since_epoch()).count();
        const pb::JobState state = requeue ? pb::JOB_STATE_QUEUED : pb::JOB_STATE_INTERRUPTED;
        pb::JobEvent event;
        event.set_job_id(id);
        event.set_sequence(last_sequence(c, id) + 1);
        event.set_unix_ms(now);
        event.mutable_state()->set_state(state);
        info.set_state(state);
        info.set_last_sequence(event.sequence());
        if (requeue) {
          info.clear_started_unix_ms();
        } else {
          info.set_finished_unix_ms(now);
          *info.mutable_error() = error;
          *event.mutable_state()->mutable_error() = error;
        }
        c.exec("UPDATE a3d_jobs SET state = $1, finished_ms = $2, info = $3, lease_token = NULL,"
               " lease_replica = NULL, lease_until = NULL, cancel_requested = false WHERE id = $4",
               pg::Params().int8(state).int8(info.finished_unix_ms()).bytes(info.SerializeAsString()).text(id),
               "recovering a job");
        c.exec("INSERT INTO a3d_events (job_id, seq, event) VALUES ($1, $2, $3)",
               pg::Params().text(id).int8(event.sequence()).bytes(event.SerializeAsString()),
               "appending an event");
        out.push_back({id, state});
      }
    });
  });
  return out;
}

std::optional<pb::Job> PostgresJobStore::cancel_queued(const std::string& id, const pb::JobError& error) {
  std::optional<pb::Job> out;
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      const pg::Result r = c.exec("SELECT info FROM a3d_jobs WHERE id = $1 AND state = 1 FOR UPDATE",
                                  pg::Params().text(id), "locking a queued job");
      if (r.rows() == 0) return;
      pb::Job info = parse<pb::Job>(r.bytes(0, 0), "job");
      const int64_t now = std::chrono::duration_cast<std::chrono::milliseconds>(
                              std::chrono::system_clock::now().time_since_epoch()).count();
      pb::JobEvent event;
      event.set_job_id(id);
      event.set_sequence(last_sequence(c, id) + 1);
      event.set_unix_ms(now);
      event.mutable_state()->set_state(pb::JOB_STATE_CANCELLED);
      *event.mutable_state()->mutable_error() = error;
      info.set_state(pb::JOB_STATE_CANCELLED);
      info.set_finished_unix_ms(now);
      info.set_last_sequence(event.sequence());
      *info.mutable_error() = error;
      c.exec("UPDATE a3d_jobs SET state = 5, finished_ms = $1, info = $2 WHERE id = $3",
             pg::Params().int8(now).bytes(info.SerializeAsString()).text(id), "cancelling a queued job");
      c.exec("INSERT INTO a3d_events (job_id, seq, event) VALUES ($1, $2, $3)",
             pg::Params().text(id).int8(event.sequence()).bytes(event.SerializeAsString()),
             "appending an event");
      out = std::move(info);
    });
  });
  return out;
}

void PostgresJobStore::request_cancel(const std::string& id) {
  write([&] {
    pool_->with([&](pg::Connection& c) {
      c.exec("UPDATE a3d_jobs SET cancel_requested = true WHERE id = $1 AND state = 2",
             pg::Params().text(id), "requesting a cancel");
    });
  });
}

void PostgresJobStore::finish_with_result(const pb::Job& info, const pb::JobEvent& event,
                                          const std::string& bytes) {
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      update_leased(c, info);
      c.exec("INSERT INTO a3d_results (job_id, bytes) VALUES ($1, $2)"
             " ON CONFLICT (job_id) DO UPDATE SET bytes = excluded.bytes",
             pg::Params().text(info.id()).bytes(bytes), "writing a result");
      insert_event_leased(c, event, /*checked=*/true);
    });
  });
  drop_lease(info.id());
}

// ---------------------------------------------------------------------------------------------
// Notifications: one connection that LISTENs; triggers on the tables send them (see migrate()).

std::vector<Notice> PostgresJobStore::wait_notices(std::chrono::milliseconds timeout) {
  std::vector<Notice> out;
  try {
    if (!listener_ || listener_->broken()) {
      listener_.reset();
      listener_ = std::make_unique<pg::Connection>(connect_);
      listener_->exec("LISTEN a3d_queue");
      listener_->exec("LISTEN a3d_events");
      listener_->exec("LISTEN a3d_cancel");
      out.push_back({Notice::Kind::kResync, {}});
      return out;
    }
    PGconn* conn = listener_->raw();
    pollfd fd{PQsocket(conn), POLLIN, 0};
    if (::poll(&fd, 1, static_cast<int>(timeout.count())) > 0 && !PQconsumeInput(conn)) {
      spdlog::warn("job store {}: the notification connection broke: {}", describe(), PQerrorMessage(conn));
      return out;  // broken(): reconnected on the next call
    }
    while (PGnotify* n = PQnotifies(conn)) {
      const std::string channel = n->relname;
      Notice notice{Notice::Kind::kEvent, n->extra ? n->extra : ""};
      if (channel == "a3d_queue") notice.kind = Notice::Kind::kQueue;
      else if (channel == "a3d_cancel") notice.kind = Notice::Kind::kCancel;
      out.push_back(std::move(notice));
      PQfreemem(n);
    }
  } catch (const Error& e) {
    listener_.reset();
    spdlog::warn("job store {}: cannot listen for notifications: {}", describe(), e.what());
    std::this_thread::sleep_for(std::min(timeout, std::chrono::milliseconds(1000)));
  }
  return out;
}

}  // namespace a3d::server
