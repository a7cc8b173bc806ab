#include "server/job_store_sqlite.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/statvfs.h>
#include <spdlog/spdlog.h>
#include <sqlite3.h>
#include <unistd.h>

#include "core/error.h"
#include "server/asset_store.h"

namespace a3d::server {
namespace fs = std::filesystem;
namespace {

bool volume_full(int err) { return err == ENOSPC || err == EDQUOT || err == EFBIG; }

// SQLite turns ENOSPC into SQLITE_FULL, but EFBIG (a file-size limit) and EDQUOT reach us only as
// SQLITE_IOERR with the errno gone, so a failed write is checked against the volume itself.
// Returns why the volume is exhausted, or "" when it is not.
std::string exhaustion_of(const std::string& dir) {
  struct statvfs volume {};
  if (::statvfs(dir.c_str(), &volume) == 0 &&
      static_cast<uint64_t>(volume.f_bavail) * volume.f_frsize < (1u << 20))
    return "less than 1 MiB left";
  rlimit limit{};
  if (::getrlimit(RLIMIT_FSIZE, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY) {
    for (const char* name : {"/jobs.db", "/jobs.db-wal"}) {
      std::error_code ec;
      const uintmax_t size = fs::file_size(dir + name, ec);
      // Within a few pages of the limit: the next transaction cannot fit.
      if (!ec && size + (64u << 10) >= limit.rlim_cur)
        return fmt::format("the file-size limit of {} bytes is reached", limit.rlim_cur);
    }
  }
  return {};
}

// One classification of SQLite failures: a full volume is the operator's to fix and a client may
// retry elsewhere (RESOURCE_EXHAUSTED), a duplicate key is the caller's (FAILED_PRECONDITION),
// the rest is INTERNAL. Each names the data directory and the statement.
[[noreturn]] void sqlite_failure(sqlite3* db, int rc, const std::string& dir, const std::string& what) {
  const int primary = rc & 0xff;
  const int err = sqlite3_system_errno(db);
  const char* message = sqlite3_errmsg(db);
  if (primary == SQLITE_FULL || ((primary == SQLITE_IOERR || primary == SQLITE_CANTOPEN) && volume_full(err)))
    fail(ErrorCode::kResourceExhausted, "job store: the volume holding '{}' is full: {} failed ({}{}{})",
         dir, what, message, err ? ": " : "", err ? std::strerror(err) : "");
  if (primary == SQLITE_IOERR || primary == SQLITE_CANTOPEN) {
    if (const std::string why = exhaustion_of(dir); !why.empty())
      fail(ErrorCode::kResourceExhausted, "job store: the volume holding '{}' is full ({}): {} failed ({})",
           dir, why, what, message);
  }
  if (primary == SQLITE_CONSTRAINT)
    fail(ErrorCode::kFailedPrecondition, "job store: {} failed: {}", what, message);
  internal_error("job store '{}': {} failed: {}{}{}", dir, what, message, err ? ": " : "",
                 err ? std::strerror(err) : "");
}

// RAII prepared statement.
class Statement {
 public:
  Statement(sqlite3* db, const std::string& dir, const char* sql) : db_(db), dir_(dir), sql_(sql) {
    const int rc = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr);
    if (rc != SQLITE_OK) sqlite_failure(db_, rc, dir_, fmt::format("preparing '{}'", sql));
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement& bind(int i, const std::string& text) {
    sqlite3_bind_blob(stmt_, i, text.data(), static_cast<int>(text.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Statement& bind_text(int i, const std::string& text) {
    sqlite3_bind_text(stmt_, i, text.data(), static_cast<int>(text.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Statement& bind(int i, int64_t value) {
    sqlite3_bind_int64(stmt_, i, value);
    return *this;
  }
  // True while rows come; throws on errors.
  bool step() {
    int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    sqlite_failure(db_, rc, dir_, fmt::format("'{}'", sql_));
  }
  void run() { while (step()) {} }
  std::string blob(int col) const {
    const void* data = sqlite3_column_blob(stmt_, col);
    int size = sqlite3_column_bytes(stmt_, col);
    return data ? std::string(static_cast<const char*>(data), size) : std::string();
  }
  int64_t integer(int col) const { return sqlite3_column_int64(stmt_, col); }

 private:
  sqlite3* db_;
  const std::string& dir_;
  const char* sql_;
  sqlite3_stmt* stmt_ = nullptr;
};

template <typename Message>
Message parse(const std::string& bytes, const char* what) {
  Message m;
  if (!m.ParseFromString(bytes)) internal_error("job store: corrupt {} record", what);
  return m;
}

bool is_finished(pb::JobState s) {
  return s == pb::JOB_STATE_SUCCEEDED || s == pb::JOB_STATE_FAILED ||
         s == pb::JOB_STATE_CANCELLED || s == pb::JOB_STATE_INTERRUPTED;
}

}  // namespace

namespace {
// PRAGMA application_id of a jobs.db written by this server ("A3JS").
constexpr int64_t kApplicationId = 0x41334a53;
}  // namespace

SqliteJobStore::SqliteJobStore(const std::string& dir) : dir_(dir) {
  std::error_code ec;
  fs::create_directories(dir_ + "/results", ec);
  if (ec) fail(ErrorCode::kFailedPrecondition, "job store '{}': {}", dir_, ec.message());
  const std::string path = dir_ + "/jobs.db";
  // SQLite takes an empty file for an empty database; for a store that had jobs it means they
  // are gone (a truncation, a bad copy), and starting afresh would hide that.
  if (fs::is_regular_file(path, ec) && fs::file_size(path, ec) == 0 && !ec)
    fail(ErrorCode::kFailedPrecondition,
         "job store: '{}' is empty (0 bytes): the jobs it held are lost; refusing to start over "
         "it (move it away to start with an empty store)", path);
  if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
      SQLITE_OK) {
    const std::string message = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    fail(ErrorCode::kFailedPrecondition, "job store: cannot open '{}': {}", path, message);
  }
  try {
    sqlite3_busy_timeout(db_, 5000);
    sqlite3_extended_result_codes(db_, 1);
    open_schema(path);
  } catch (...) {
    sqlite3_close(db_);
    throw;
  }
  remove_temp_files();
  for (const auto& entry : fs::directory_iterator(dir_ + "/results", ec))
    if (entry.is_regular_file(ec)) result_bytes_ += static_cast<int64_t>(entry.file_size(ec));
  probe_writable();
}

// One small write at start-up, so that a store opened on a full volume says so (health, server
// info) before the first job finds out; the server then starts read-only rather than not at all.
void SqliteJobStore::probe_writable() {
  try {
    write([&] {
      std::lock_guard lock(mu_);
      int64_t starts = 0;
      {
        Statement q(db_, dir_, "PRAGMA user_version");  // counts the starts of this store
        if (q.step()) starts = q.integer(0);
      }
      exec(fmt::format("PRAGMA user_version = {}", (starts + 1) & 0x7fffffff).c_str());
    });
  } catch (const Error& e) {
    spdlog::warn("job store '{}' opened read-only: {}", dir_, e.what());
  }
}

void SqliteJobStore::open_schema(const std::string& path) {
  int64_t application_id = 0;
  int64_t objects = 0;
  bool ours = false;
  try {
    Statement id(db_, dir_, "PRAGMA application_id");
    if (id.step()) application_id = id.integer(0);
    Statement q(db_, dir_, "SELECT count(*), count(CASE WHEN name IN ('jobs', 'events') THEN 1 END)"
                           " FROM sqlite_master");
    if (q.step()) {
      objects = q.integer(0);
      ours = q.integer(1) == 2;
    }
  } catch (const Error& e) {
    fail(ErrorCode::kFailedPrecondition,
         "job store: '{}' is not a job store database ({}); refusing to start over it", path, e.what());
  }
  // A store from before the application id was set has our two tables and id 0.
  const bool fresh = application_id == 0 && objects == 0;
  if (application_id != kApplicationId && !fresh && !(application_id == 0 && ours))
    fail(ErrorCode::kFailedPrecondition,
         "job store: '{}' is an SQLite database of something else (application_id {}, {} schema "
         "objects); refusing to use it as the job store", path, application_id, objects);
  // WAL: readers do not block the writer; NORMAL sync is durable across process crashes (the
  // case a kill -9 tests), losing at most the last transactions on power loss.
  exec("PRAGMA journal_mode=WAL");
  exec("PRAGMA synchronous=NORMAL");
  exec("CREATE TABLE IF NOT EXISTS jobs (id TEXT PRIMARY KEY, state INTEGER NOT NULL,"
       " created_ms INTEGER NOT NULL, finished_ms INTEGER NOT NULL DEFAULT 0,"
       " digest TEXT NOT NULL, request BLOB NOT NULL, info BLOB NOT NULL)");
  exec("CREATE INDEX IF NOT EXISTS jobs_created ON jobs(created_ms)");
  exec("CREATE TABLE IF NOT EXISTS events (job_id TEXT NOT NULL, seq INTEGER NOT NULL,"
       " event BLOB NOT NULL, PRIMARY KEY (job_id, seq)) WITHOUT ROWID");
  // Stores from before job ownership get the column; their jobs have no owner.
  Statement owner_column(db_, dir_, "SELECT count(*) FROM pragma_table_info('jobs') WHERE name = 'owner'");
  if (owner_column.step() && owner_column.integer(0) == 0)
    exec("ALTER TABLE jobs ADD COLUMN owner TEXT NOT NULL DEFAULT ''");
  if (application_id != kApplicationId)
    exec(fmt::format("PRAGMA application_id = {}", kApplicationId).c_str());
}

// A kill during write_result leaves its temp file; nothing refers to it.
void SqliteJobStore::remove_temp_files() {
  int removed = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir_ + "/results", ec)) {
    if (entry.path().extension() != ".tmp") continue;
    std::error_code remove_ec;
    if (fs::remove(entry.path(), remove_ec)) ++removed;
  }
  if (removed > 0)
    spdlog::info("job store '{}': removed {} temp files left by an interrupted write", dir_, removed);
}

SqliteJobStore::~SqliteJobStore() { sqlite3_close(db_); }

void SqliteJobStore::exec(const char* sql) const {
  const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, nullptr);
  if (rc != SQLITE_OK) sqlite_failure(db_, rc, dir_, fmt::format("'{}'", sql));
}

// After a failed COMMIT SQLite may already have rolled the transaction back (it does on a full
// disk); a second ROLLBACK would then fail, and it must not replace the error being reported.
void SqliteJobStore::rollback_quietly() const {
  if (!sqlite3_get_autocommit(db_)) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
}

std::string SqliteJobStore::describe() const { return "SQLite '" + dir_ + "/jobs.db'"; }

namespace {
void insert_row(sqlite3* db, const std::string& dir, const StoredJob& job) {
  Statement(db, dir, "INSERT INTO jobs (id, state, created_ms, digest, request, info, owner)"
                     " VALUES (?, ?, ?, ?, ?, ?, ?)")
      .bind_text(1, job.info.id())
      .bind(2, static_cast<int64_t>(job.info.state()))
      .bind(3, job.info.created_unix_ms())
      .bind_text(4, job.request_digest)
      .bind(5, job.request.SerializeAsString())
      .bind(6, job.info.SerializeAsString())
      .bind_text(7, job.owner)
      .run();
}
void update_row(sqlite3* db, const std::string& dir, const pb::Job& info) {
  Statement(db, dir, "UPDATE jobs SET state = ?, finished_ms = ?, info = ? WHERE id = ?")
      .bind(1, static_cast<int64_t>(info.state()))
      .bind(2, info.finished_unix_ms())
      .bind(3, info.SerializeAsString())
      .bind_text(4, info.id())
      .run();
}
void insert_event(sqlite3* db, const std::string& dir, const pb::JobEvent& event) {
  Statement(db, dir, "INSERT INTO events (job_id, seq, event) VALUES (?, ?, ?)")
      .bind_text(1, event.job_id())
      .bind(2, event.sequence())
      .bind(3, event.SerializeAsString())
      .run();
}
}  // namespace

void SqliteJobStore::insert(const StoredJob& job) {
  write([&] {
    std::lock_guard lock(mu_);
    insert_row(db_, dir_, job);
  });
}

void SqliteJobStore::insert_with_event(const StoredJob& job, const pb::JobEvent& event) {
  write([&] {
    std::lock_guard lock(mu_);
    exec("BEGIN IMMEDIATE");
    try {
      insert_row(db_, dir_, job);
      insert_event(db_, dir_, event);
      exec("COMMIT");
    } catch (...) {
      rollback_quietly();
      throw;
    }
  });
}

void SqliteJobStore::update(const pb::Job& info) {
  write([&] {
    std::lock_guard lock(mu_);
    update_row(db_, dir_, info);
  });
}

void SqliteJobStore::append_event(const pb::JobEvent& event) {
  write([&] {
    std::lock_guard lock(mu_);
    insert_event(db_, dir_, event);
  });
}

void SqliteJobStore::update_with_event(const pb::Job& info, const pb::JobEvent& event) {
  write([&] {
    std::lock_guard lock(mu_);
    exec("BEGIN IMMEDIATE");
    try {
      update_row(db_, dir_, info);
      insert_event(db_, dir_, event);
      exec("COMMIT");
    } catch (...) {
      rollback_quietly();
      throw;
    }
  });
}

void SqliteJobStore::replace_ending(const pb::Job& info, const pb::JobEvent& event) {
  write([&] {
    std::lock_guard lock(mu_);
    exec("BEGIN IMMEDIATE");
    try {
      update_row(db_, dir_, info);
      Statement(db_, dir_, "UPDATE events SET event = ? WHERE job_id = ? AND seq = ?")
          .bind(1, event.SerializeAsString())
          .bind_text(2, event.job_id())
          .bind(3, event.sequence())
          .run();
      exec("COMMIT");
    } catch (...) {
      rollback_quietly();
      throw;
    }
  });
}

std::optional<StoredJob> SqliteJobStore::load(const std::string& id) const {
  std::lock_guard lock(mu_);
  Statement q(db_, dir_, "SELECT info, request, digest, owner FROM jobs WHERE id = ?");
  q.bind_text(1, id);
  if (!q.step()) return std::nullopt;
  StoredJob job;
  job.info = parse<pb::Job>(q.blob(0), "job");
  job.request = parse<pb::JobRequest>(q.blob(1), "request");
  job.request_digest = q.blob(2);
  job.owner = q.blob(3);
  return job;
}

std::vector<pb::JobEvent> SqliteJobStore::events(const std::string& id, int64_t after_sequence) const {
  std::lock_guard lock(mu_);
  Statement q(db_, dir_, "SELECT event FROM events WHERE job_id = ? AND seq > ? ORDER BY seq");
  q.bind_text(1, id).bind(2, after_sequence);
  std::vector<pb::JobEvent> out;
  while (q.step()) out.push_back(parse<pb::JobEvent>(q.blob(0), "event"));
  return out;
}

std::vector<pb::Job> SqliteJobStore::list(const std::vector<pb::JobState>& states, int limit,
                                    int64_t created_before_ms,
                                    const std::optional<std::string>& owner) const {
  std::lock_guard lock(mu_);
  Statement q(db_, dir_, "SELECT info, state FROM jobs WHERE created_ms < ?"
                         " AND (? OR owner = '' OR owner = ?) ORDER BY created_ms DESC, id");
  q.bind(1, created_before_ms > 0 ? created_before_ms : INT64_MAX);
  q.bind(2, static_cast<int64_t>(!owner.has_value()));
  q.bind_text(3, owner.value_or(""));
  std::vector<pb::Job> out;
  while (static_cast<int>(out.size()) < limit && q.step()) {
    const auto state = static_cast<pb::JobState>(q.integer(1));
    if (!states.empty() && std::find(states.begin(), states.end(), state) == states.end()) continue;
    out.push_back(parse<pb::Job>(q.blob(0), "job"));
  }
  return out;
}

std::vector<StoredJob> SqliteJobStore::unfinished() const {
  std::vector<std::string> ids;
  {
    std::lock_guard lock(mu_);
    Statement q(db_, dir_, "SELECT id FROM jobs WHERE state IN (?, ?) ORDER BY created_ms");
    q.bind(1, static_cast<int64_t>(pb::JOB_STATE_QUEUED))
        .bind(2, static_cast<int64_t>(pb::JOB_STATE_RUNNING));
    while (q.step()) ids.push_back(q.blob(0));
  }
  std::vector<StoredJob> out;
  for (const std::string& id : ids)
    if (auto job = load(id)) out.push_back(std::move(*job));
  return out;
}

std::string SqliteJobStore::result_path(const std::string& id) const {
  return dir_ + "/results/" + id + ".pb";
}

std::string SqliteJobStore::write_result(const std::string& id, const std::string& bytes) {
  const std::string digest = sha256_hex(bytes);
  write([&] {
    const std::string path = result_path(id);
    const std::string temp = path + ".tmp";
    // POSIX calls rather than stdio, so that the errno of the call that failed is the one reported.
    auto failed = [&](const char* step) {
      const int err = errno;
      std::error_code ignored;
      fs::remove(temp, ignored);  // a half-written temp file would keep the volume full
      if (volume_full(err))
        fail(ErrorCode::kResourceExhausted, "job store: the volume holding '{}' is full: {} '{}' failed: {}",
             dir_, step, temp, std::strerror(err));
      internal_error("job store: {} '{}' failed: {}", step, temp, std::strerror(err));
    };
    const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) failed("creating");
    size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        if (n == 0) errno = ENOSPC;
        const int err = errno;
        ::close(fd);
        errno = err;
        failed("writing");
      }
      done += static_cast<size_t>(n);
    }
    if (::fsync(fd) != 0) {
      const int err = errno;
      ::close(fd);
      errno = err;
      failed("syncing");
    }
    if (::close(fd) != 0) failed("closing");
    std::error_code ec;
    fs::rename(temp, path, ec);
    if (ec) {
      errno = ec.value();
      failed("renaming");
    }
    result_bytes_ += static_cast<int64_t>(bytes.size());
  });
  return digest;
}

int64_t SqliteJobStore::result_size(const std::string& id) const {
  std::error_code ec;
  const uintmax_t size = fs::file_size(result_path(id), ec);
  return ec ? -1 : static_cast<int64_t>(size);
}

std::optional<std::string> SqliteJobStore::read_result(const std::string& id) const {
  std::ifstream in(result_path(id), std::ios::binary);
  if (!in) return std::nullopt;
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void SqliteJobStore::remove_job_locked(const std::string& id) {
  Statement(db_, dir_, "DELETE FROM events WHERE job_id = ?").bind_text(1, id).run();
  Statement(db_, dir_, "DELETE FROM jobs WHERE id = ?").bind_text(1, id).run();
  std::error_code ec;
  const uintmax_t size = fs::file_size(result_path(id), ec);
  if (!ec && fs::remove(result_path(id), ec)) result_bytes_ -= static_cast<int64_t>(size);
}

int64_t SqliteJobStore::data_bytes() const {
  int64_t bytes = result_bytes_.load();
  for (const char* name : {"/jobs.db", "/jobs.db-wal", "/jobs.db-shm"}) {
    std::error_code ec;
    const uintmax_t size = fs::file_size(dir_ + name, ec);
    if (!ec) bytes += static_cast<int64_t>(size);
  }
  return bytes;
}

std::vector<std::string> SqliteJobStore::referenced_assets() const {
  std::lock_guard lock(mu_);
  Statement q(db_, dir_, "SELECT request FROM jobs");
  std::vector<std::string> out;
  while (q.step()) {
    std::string digest = referenced_asset(parse<pb::JobRequest>(q.blob(0), "request"));
    if (!digest.empty()) out.push_back(std::move(digest));
  }
  return out;
}

bool SqliteJobStore::remove_if(const std::string& id, pb::JobState state) {
  bool removed = false;
  write([&] {
    std::lock_guard lock(mu_);
    exec("BEGIN IMMEDIATE");
    try {
      Statement q(db_, dir_, "SELECT state FROM jobs WHERE id = ?");
      q.bind_text(1, id);
      removed = q.step() && q.integer(0) == static_cast<int64_t>(state);
      if (removed) remove_job_locked(id);
      exec("COMMIT");
    } catch (...) {
      rollback_quietly();
      throw;
    }
  });
  return removed;
}

int SqliteJobStore::expire(int64_t finished_before_ms, int max_kept) {
  std::lock_guard lock(mu_);
  std::vector<std::string> doomed;
  {
    // Newest finished first: everything past `max_kept`, or finished too long ago, goes.
    Statement q(db_, dir_, "SELECT id, finished_ms, state FROM jobs WHERE finished_ms > 0"
                     " ORDER BY finished_ms DESC");
    int kept = 0;
    while (q.step()) {
      if (!is_finished(static_cast<pb::JobState>(q.integer(2)))) continue;
      if (q.integer(1) < finished_before_ms || kept >= max_kept) doomed.push_back(q.blob(0));
      else ++kept;
    }
  }
  if (doomed.empty()) return 0;
  exec("BEGIN IMMEDIATE");
  try {
    for (const std::string& id : doomed) remove_job_locked(id);
    exec("COMMIT");
  } catch (...) {
    rollback_quietly();
    throw;
  }
  return static_cast<int>(doomed.size());
}

}  // namespace a3d::server
