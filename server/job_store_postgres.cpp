#include "server/job_store_postgres.h"

#include <fstream>

#include <spdlog/spdlog.h>

#include "server/asset_store.h"

namespace a3d::server {
namespace {

// pg_advisory_xact_lock key of schema migrations ("A3JS", as the SQLite application_id).
constexpr int64_t kMigrationLock = 0x41334a53;

// Step N brings the schema from version N-1 to N. Steps are append-only: a released step never
// changes, so every replica that knows version N agrees on what it means.
const char* const kMigrations[] = {
    // 1: records, the event log and results. Events and results go with their job (cascade).
    "CREATE TABLE a3d_jobs (id text PRIMARY KEY, state integer NOT NULL,"
    " created_ms bigint NOT NULL, finished_ms bigint NOT NULL DEFAULT 0, digest text NOT NULL,"
    " request bytea NOT NULL, info bytea NOT NULL, owner text NOT NULL DEFAULT '');"
    "CREATE INDEX a3d_jobs_created ON a3d_jobs (created_ms);"
    "CREATE INDEX a3d_jobs_unfinished ON a3d_jobs (created_ms) WHERE state IN (1, 2);"
    "CREATE INDEX a3d_jobs_finished ON a3d_jobs (finished_ms) WHERE finished_ms > 0;"
    "CREATE TABLE a3d_events (job_id text NOT NULL REFERENCES a3d_jobs (id) ON DELETE CASCADE,"
    " seq bigint NOT NULL, event bytea NOT NULL, PRIMARY KEY (job_id, seq));"
    "CREATE TABLE a3d_results (job_id text PRIMARY KEY REFERENCES a3d_jobs (id) ON DELETE CASCADE,"
    " bytes bytea NOT NULL);"
    // Results are mostly compressed images already: compressing them again costs CPU for nothing.
    "ALTER TABLE a3d_results ALTER COLUMN bytes SET STORAGE EXTERNAL;",

    // 2: the deployment's queue (pool, priority, arrival order), leases on running jobs,
    // cancel requests, and the notifications that wake replicas: a queued job (a3d_queue, payload
    // the pool), a new or replaced event (a3d_events, payload the job id), a cancel request
    // (a3d_cancel). Triggers send them, so every writer notifies, in the writing transaction.
    "ALTER TABLE a3d_jobs ADD COLUMN heavy boolean NOT NULL DEFAULT false,"
    " ADD COLUMN priority integer NOT NULL DEFAULT 0, ADD COLUMN queue_order bigserial,"
    " ADD COLUMN lease_token text, ADD COLUMN lease_replica text, ADD COLUMN lease_until timestamptz,"
    " ADD COLUMN cancel_requested boolean NOT NULL DEFAULT false;"
    "CREATE INDEX a3d_jobs_queue ON a3d_jobs (heavy, priority DESC, queue_order) WHERE state = 1;"
    "CREATE INDEX a3d_jobs_leases ON a3d_jobs (lease_replica) WHERE state = 2;"
    "CREATE FUNCTION a3d_notify_event() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN"
    " PERFORM pg_notify('a3d_events', NEW.job_id); RETURN NULL; END $$;"
    "CREATE TRIGGER a3d_events_notify AFTER INSERT OR UPDATE ON a3d_events"
    " FOR EACH ROW EXECUTE FUNCTION a3d_notify_event();"
    "CREATE FUNCTION a3d_notify_job() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN"
    " IF NEW.state = 1 AND (TG_OP = 'INSERT' OR OLD.state <> 1) THEN"
    " PERFORM pg_notify('a3d_queue', CASE WHEN NEW.heavy THEN 'heavy' ELSE 'light' END); END IF;"
    " IF TG_OP = 'UPDATE' AND NEW.cancel_requested AND NOT OLD.cancel_requested THEN"
    " PERFORM pg_notify('a3d_cancel', NEW.id); END IF;"
    " RETURN NULL; END $$;"
    "CREATE TRIGGER a3d_jobs_notify AFTER INSERT OR UPDATE ON a3d_jobs"
    " FOR EACH ROW EXECUTE FUNCTION a3d_notify_job();",

    // 3: uploaded assets, content-addressed, for every replica.
    "CREATE TABLE a3d_assets (sha256 text PRIMARY KEY, bytes bytea NOT NULL,"
    " created_ms bigint NOT NULL);"
    "ALTER TABLE a3d_assets ALTER COLUMN bytes SET STORAGE EXTERNAL;",
};
static_assert(std::size(kMigrations) == PostgresJobStore::kSchemaVersion);

template <typename Message>
Message parse(const std::string& bytes, const char* what) {
  Message m;
  if (!m.ParseFromString(bytes)) internal_error("job store: corrupt {} record", what);
  return m;
}

constexpr const char* kTerminalStates = "(3, 4, 5, 6)";

StoredJob stored_of(const pg::Result& r, int row) {
  StoredJob job;
  job.info = parse<pb::Job>(r.bytes(row, 0), "job");
  job.request = parse<pb::JobRequest>(r.bytes(row, 1), "request");
  job.request_digest = r.bytes(row, 2);
  job.owner = r.bytes(row, 3);
  return job;
}

void insert_row(pg::Connection& c, const StoredJob& job) {
  c.exec("INSERT INTO a3d_jobs (id, state, created_ms, digest, request, info, owner)"
         " VALUES ($1, $2, $3, $4, $5, $6, $7)",
         pg::Params()
             .text(job.info.id())
             .int8(job.info.state())
             .int8(job.info.created_unix_ms())
             .text(job.request_digest)
             .bytes(job.request.SerializeAsString())
             .bytes(job.info.SerializeAsString())
             .text(job.owner),
         "inserting a job");
}

bool terminal(pb::JobState s) {
  return s == pb::JOB_STATE_SUCCEEDED || s == pb::JOB_STATE_FAILED || s == pb::JOB_STATE_CANCELLED ||
         s == pb::JOB_STATE_INTERRUPTED;
}

}  // namespace

void PostgresJobStore::update_leased(pg::Connection& c, const pb::Job& info) {
  const std::optional<std::string> lease = lease_of(info.id());
  if (!lease) {
    c.exec("UPDATE a3d_jobs SET state = $1, finished_ms = $2, info = $3 WHERE id = $4",
           pg::Params()
               .int8(info.state())
               .int8(info.finished_unix_ms())
               .bytes(info.SerializeAsString())
               .text(info.id()),
           "updating a job");
    return;
  }
  // The lease is checked in the statement that writes: a replica that lost it writes nothing.
  const pg::Result r = c.exec(
      "UPDATE a3d_jobs SET state = $1, finished_ms = $2, info = $3,"
      " lease_token = CASE WHEN $5 = 1 THEN NULL ELSE lease_token END,"
      " lease_replica = CASE WHEN $5 = 1 THEN NULL ELSE lease_replica END,"
      " lease_until = CASE WHEN $5 = 1 THEN NULL ELSE lease_until END"
      " WHERE id = $4 AND lease_token = $6",
      pg::Params()
          .int8(info.state())
          .int8(info.finished_unix_ms())
          .bytes(info.SerializeAsString())
          .text(info.id())
          .int8(terminal(info.state()) ? 1 : 0)
          .text(*lease),
      "updating a leased job");
  if (r.affected() == 0)
    throw LeaseLost(fmt::format("job store {}: job '{}' is no longer leased to this replica ({})",
                                describe(), info.id(), replica_));
}

void PostgresJobStore::insert_event_leased(pg::Connection& c, const pb::JobEvent& event, bool checked) {
  const std::optional<std::string> lease = checked ? std::nullopt : lease_of(event.job_id());
  if (!lease) {
    c.exec("INSERT INTO a3d_events (job_id, seq, event) VALUES ($1, $2, $3)",
           pg::Params().text(event.job_id()).int8(event.sequence()).bytes(event.SerializeAsString()),
           "appending an event");
    return;
  }
  const pg::Result r = c.exec(
      "INSERT INTO a3d_events (job_id, seq, event) SELECT $1, $2, $3"
      " WHERE EXISTS (SELECT 1 FROM a3d_jobs WHERE id = $1 AND lease_token = $4)",
      pg::Params().text(event.job_id()).int8(event.sequence()).bytes(event.SerializeAsString()).text(*lease),
      "appending a leased job's event");
  if (r.affected() == 0)
    throw LeaseLost(fmt::format("job store {}: job '{}' is no longer leased to this replica ({})",
                                describe(), event.job_id(), replica_));
}

void PostgresJobStore::after_write(const pb::Job& info) {
  if (terminal(info.state())) drop_lease(info.id());
}

std::string read_password_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) invalid_argument("job_store_password_file: '{}' cannot be read", path);
  std::string line;
  std::getline(in, line);
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line.empty()) invalid_argument("job_store_password_file: '{}' is empty", path);
  return line;
}

PostgresJobStore::PostgresJobStore(const PostgresOptions& options) {
  pg::check_conninfo(options.conninfo);
  connect_ = pg::ConnectOptions{options.conninfo, {}};
  if (!options.password_file.empty()) connect_.password = read_password_file(options.password_file);
  try {
    pool_ = std::make_unique<pg::Pool>(connect_, std::max(1, options.connections));
  } catch (const Error& e) {
    // Unreachable at start-up is a configuration problem to report, not a state to wait in.
    fail(ErrorCode::kFailedPrecondition, "{} (job_store)", e.what());
  }
  migrate();
  spdlog::info("job store {} ready (schema version {})", describe(), kSchemaVersion);
}

PostgresJobStore::~PostgresJobStore() = default;

std::string PostgresJobStore::describe() const { return "PostgreSQL " + pool_->where(); }

// Replicas that start together all get here: the advisory lock makes them take turns, and each
// applies only the steps the database does not have yet. DDL is transactional in PostgreSQL, so
// a replica killed mid-migration leaves the previous version intact.
void PostgresJobStore::migrate() {
  pool_->transaction([&](pg::Connection& c) {
    c.exec("SELECT pg_advisory_xact_lock($1)", pg::Params().int8(kMigrationLock),
           "taking the migration lock");
    c.exec("CREATE TABLE IF NOT EXISTS a3d_schema_migrations (version integer PRIMARY KEY,"
           " applied_ms bigint NOT NULL)", {}, "creating a3d_schema_migrations");
    const pg::Result r = c.exec("SELECT coalesce(max(version), 0) FROM a3d_schema_migrations", {},
                                "reading the schema version");
    const int64_t at = r.int8(0, 0);
    if (at > kSchemaVersion)
      fail(ErrorCode::kFailedPrecondition,
           "job_store: the database {} is at schema version {}, newer than this server's {}; "
           "run a server at least as new as the one that migrated it", describe(), at, kSchemaVersion);
    for (int64_t v = at + 1; v <= kSchemaVersion; ++v) {
      c.exec_script(kMigrations[v - 1], fmt::format("schema migration step {}", v).c_str());
      c.exec("INSERT INTO a3d_schema_migrations (version, applied_ms)"
             " VALUES ($1, (extract(epoch FROM now()) * 1000)::bigint)",
             pg::Params().int8(v), "recording the schema version");
      spdlog::info("job store {}: schema migrated to version {}", describe(), v);
    }
  });
}

int PostgresJobStore::schema_version() const {
  int version = 0;
  pool_->with([&](pg::Connection& c) {
    version = static_cast<int>(
        c.exec("SELECT coalesce(max(version), 0) FROM a3d_schema_migrations").int8(0, 0));
  });
  return version;
}

void PostgresJobStore::insert(const StoredJob& job) {
  write([&] { pool_->with([&](pg::Connection& c) { insert_row(c, job); }); });
}

void PostgresJobStore::insert_with_event(const StoredJob& job, const pb::JobEvent& event) {
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      insert_row(c, job);
      insert_event_leased(c, event);
    });
  });
}

void PostgresJobStore::update(const pb::Job& info) {
  write([&] { pool_->with([&](pg::Connection& c) { update_leased(c, info); }); });
  after_write(info);
}

void PostgresJobStore::append_event(const pb::JobEvent& event) {
  write([&] { pool_->with([&](pg::Connection& c) { insert_event_leased(c, event); }); });
}

void PostgresJobStore::update_with_event(const pb::Job& info, const pb::JobEvent& event) {
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      update_leased(c, info);
      insert_event_leased(c, event, /*checked=*/lease_of(info.id()).has_value());
    });
  });
  after_write(info);
}

void PostgresJobStore::replace_ending(const pb::Job& info, const pb::JobEvent& event) {
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      update_leased(c, info);
      c.exec("UPDATE a3d_events SET event = $1 WHERE job_id = $2 AND seq = $3",
             pg::Params().bytes(event.SerializeAsString()).text(event.job_id()).int8(event.sequence()),
             "replacing a job's final event");
    });
  });
}

std::optional<StoredJob> PostgresJobStore::load(const std::string& id) const {
  std::optional<StoredJob> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT info, request, digest, owner FROM a3d_jobs WHERE id = $1",
                                pg::Params().text(id), "loading a job");
    if (r.rows() > 0) out = stored_of(r, 0);
  });
  return out;
}

std::vector<pb::JobEvent> PostgresJobStore::events(const std::string& id, int64_t after_sequence) const {
  std::vector<pb::JobEvent> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT event FROM a3d_events WHERE job_id = $1 AND seq > $2 ORDER BY seq",
                                pg::Params().text(id).int8(after_sequence), "reading events");
    for (int i = 0; i < r.rows(); ++i) out.push_back(parse<pb::JobEvent>(r.bytes(i, 0), "event"));
  });
  return out;
}

std::vector<pb::Job> PostgresJobStore::list(const std::vector<pb::JobState>& states, int limit,
                                            int64_t created_before_ms,
                                            const std::optional<std::string>& owner) const {
  // The states are enum values, written into the statement as integers (nothing from a client's
  // text reaches it).
  std::string state_filter;
  for (pb::JobState s : states)
    state_filter += (state_filter.empty() ? "" : ", ") + std::to_string(static_cast<int>(s));
  const std::string sql = fmt::format(
      "SELECT info FROM a3d_jobs WHERE created_ms < $1 AND ($2 = 1 OR owner = '' OR owner = $3){}"
      " ORDER BY created_ms DESC, id LIMIT $4",
      state_filter.empty() ? "" : " AND state IN (" + state_filter + ")");
  std::vector<pb::Job> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec(sql.c_str(),
                                pg::Params()
                                    .int8(created_before_ms > 0 ? created_before_ms : INT64_MAX)
                                    .int8(owner.has_value() ? 0 : 1)
                                    .text(owner.value_or(""))
                                    .int8(std::max(limit, 0)),
                                "listing jobs");
    for (int i = 0; i < r.rows(); ++i) out.push_back(parse<pb::Job>(r.bytes(i, 0), "job"));
  });
  return out;
}

std::vector<StoredJob> PostgresJobStore::unfinished() const {
  std::vector<StoredJob> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT info, request, digest, owner FROM a3d_jobs"
                                " WHERE state IN (1, 2) ORDER BY created_ms, id", {},
                                "listing unfinished jobs");
    for (int i = 0; i < r.rows(); ++i) out.push_back(stored_of(r, i));
  });
  return out;
}

std::string PostgresJobStore::write_result(const std::string& id, const std::string& bytes) {
  const std::string digest = sha256_hex(bytes);
  write([&] {
    pool_->with([&](pg::Connection& c) {
      c.exec("INSERT INTO a3d_results (job_id, bytes) VALUES ($1, $2)"
             " ON CONFLICT (job_id) DO UPDATE SET bytes = excluded.bytes",
             pg::Params().text(id).bytes(bytes), "writing a result");
    });
  });
  return digest;
}

int64_t PostgresJobStore::result_size(const std::string& id) const {
  int64_t size = -1;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT octet_length(bytes)::bigint FROM a3d_results WHERE job_id = $1",
                                pg::Params().text(id), "reading a result's size");
    if (r.rows() > 0) size = r.int8(0, 0);
  });
  return size;
}

std::optional<std::string> PostgresJobStore::read_result(const std::string& id) const {
  std::optional<std::string> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT bytes FROM a3d_results WHERE job_id = $1",
                                pg::Params().text(id), "reading a result");
    if (r.rows() > 0) out = r.bytes(0, 0);
  });
  return out;
}

int64_t PostgresJobStore::data_bytes() const {
  int64_t bytes = 0;
  pool_->with([&](pg::Connection& c) {
    bytes = c.exec("SELECT (pg_total_relation_size('a3d_jobs') + pg_total_relation_size('a3d_events')"
                   " + pg_total_relation_size('a3d_results') + pg_total_relation_size('a3d_assets'))::bigint",
                   {}, "measuring the store")
                .int8(0, 0);
  });
  return bytes;
}

std::vector<std::string> PostgresJobStore::referenced_assets() const {
  std::vector<std::string> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT request FROM a3d_jobs", {}, "reading requests");
    for (int i = 0; i < r.rows(); ++i) {
      std::string digest = referenced_asset(parse<pb::JobRequest>(r.bytes(i, 0), "request"));
      if (!digest.empty()) out.push_back(std::move(digest));
    }
  });
  return out;
}

int PostgresJobStore::expire(int64_t finished_before_ms, int max_kept) {
  int removed = 0;
  write([&] {
    pool_->with([&](pg::Connection& c) {
      // Newest finished first: everything past `max_kept`, or finished too long ago, goes (its
      // events and result with it, by cascade).
      const std::string sql = fmt::format(
          "WITH ranked AS (SELECT id, finished_ms, row_number() OVER (ORDER BY finished_ms DESC, id)"
          " AS rank FROM a3d_jobs WHERE finished_ms > 0 AND state IN {})"
          " DELETE FROM a3d_jobs j USING ranked r WHERE j.id = r.id"
          " AND (r.finished_ms < $1 OR r.rank > $2)", kTerminalStates);
      removed = c.exec(sql.c_str(), pg::Params().int8(finished_before_ms).int8(max_kept),
                       "expiring finished jobs")
                    .affected();
    });
  });
  return removed;
}

bool PostgresJobStore::remove_if(const std::string& id, pb::JobState state) {
  bool removed = false;
  write([&] {
    pool_->with([&](pg::Connection& c) {
      removed = c.exec("DELETE FROM a3d_jobs WHERE id = $1 AND state = $2",
                       pg::Params().text(id).int8(state), "removing a job")
                    .affected() > 0;
    });
  });
  return removed;
}

void PostgresJobStore::put_asset(const std::string& sha256, const std::string& bytes) {
  write([&] {
    pool_->with([&](pg::Connection& c) {
      c.exec("INSERT INTO a3d_assets (sha256, bytes, created_ms)"
             " VALUES ($1, $2, (extract(epoch FROM now()) * 1000)::bigint) ON CONFLICT (sha256) DO NOTHING",
             pg::Params().text(sha256).bytes(bytes), "storing an asset");
    });
  });
}

bool PostgresJobStore::has_asset(const std::string& sha256) const {
  bool present = false;
  pool_->with([&](pg::Connection& c) {
    present = c.exec("SELECT 1 FROM a3d_assets WHERE sha256 = $1", pg::Params().text(sha256),
                     "looking an asset up").rows() > 0;
  });
  return present;
}

std::optional<std::string> PostgresJobStore::get_asset(const std::string& sha256) const {
  std::optional<std::string> out;
  pool_->with([&](pg::Connection& c) {
    const pg::Result r = c.exec("SELECT bytes FROM a3d_assets WHERE sha256 = $1", pg::Params().text(sha256),
                                "reading an asset");
    if (r.rows() > 0) out = r.bytes(0, 0);
  });
  return out;
}

int64_t PostgresJobStore::remove_unreferenced_assets(const std::vector<std::string>& referenced,
                                                     double min_age_s) {
  const std::set<std::string> keep(referenced.begin(), referenced.end());
  int64_t freed = 0;
  write([&] {
    pool_->transaction([&](pg::Connection& c) {
      const pg::Result r = c.exec(
          "SELECT sha256, octet_length(bytes)::bigint FROM a3d_assets"
          " WHERE created_ms < (extract(epoch FROM now()) * 1000)::bigint - $1",
          pg::Params().int8(static_cast<int64_t>(min_age_s * 1000)), "listing old assets");
      for (int i = 0; i < r.rows(); ++i) {
        const std::string digest = r.bytes(i, 0);
        if (keep.count(digest)) continue;
        c.exec("DELETE FROM a3d_assets WHERE sha256 = $1", pg::Params().text(digest), "removing an asset");
        freed += r.int8(i, 1);
      }
    });
  });
  return freed;
}

}  // namespace a3d::server
