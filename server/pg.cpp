#include "server/pg.h"

#include <cstring>

#include <endian.h>
#include <libpq-fe.h>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::server::pg {
namespace {

// OIDs of the built-in types the store binds (pg_type.h; stable across server versions).
constexpr unsigned kByteaOid = 17;
constexpr unsigned kInt8Oid = 20;
constexpr unsigned kTextOid = 25;

std::string trimmed(const char* message) {
  std::string s = message ? message : "";
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

// SQLSTATE classes (PostgreSQL appendix A): a taken key is the caller's, a full disk or too many
// connections the operator's (a client may retry), a lost server transient, the rest internal.
// An error without SQLSTATE is libpq's own: the connection failed, not the statement.
ErrorCode classify(const std::string& state, bool connection_lost) {
  if (connection_lost || state.empty() || state.rfind("08", 0) == 0 || state == "57P01" || state == "57P02" ||
      state == "57P03")
    return ErrorCode::kUnavailable;
  if (state == "23505" || state == "23503" || state == "28000" || state == "28P01")
    return ErrorCode::kFailedPrecondition;
  if (state.rfind("53", 0) == 0) return ErrorCode::kResourceExhausted;
  return ErrorCode::kInternal;
}

// The server's notices and warnings (a shutdown in progress, a skipped CREATE … IF NOT EXISTS)
// go to the log rather than straight to stderr.
void log_notice(void*, const char* message) { spdlog::debug("PostgreSQL: {}", trimmed(message)); }

}  // namespace

Params& Params::text(const std::string& value) {
  values_.push_back(value);
  lengths_.push_back(static_cast<int>(value.size()));
  formats_.push_back(1);
  types_.push_back(kTextOid);
  return *this;
}

Params& Params::bytes(const std::string& value) {
  text(value);
  types_.back() = kByteaOid;
  return *this;
}

Params& Params::int8(int64_t value) {
  const uint64_t be = htobe64(static_cast<uint64_t>(value));
  text(std::string(reinterpret_cast<const char*>(&be), sizeof be));
  types_.back() = kInt8Oid;
  return *this;
}

std::vector<const char*> Params::pointers() const {
  std::vector<const char*> out;
  for (const std::string& v : values_) out.push_back(v.data());
  return out;
}

Result::Result(PGresult* result) : result_(result, PQclear) {}

int Result::rows() const { return PQntuples(result_.get()); }

bool Result::null(int row, int col) const { return PQgetisnull(result_.get(), row, col) != 0; }

std::string Result::bytes(int row, int col) const {
  return std::string(PQgetvalue(result_.get(), row, col),
                     static_cast<size_t>(PQgetlength(result_.get(), row, col)));
}

int64_t Result::int8(int row, int col) const {
  const char* data = PQgetvalue(result_.get(), row, col);
  switch (PQgetlength(result_.get(), row, col)) {
    case 8: { uint64_t v; std::memcpy(&v, data, 8); return static_cast<int64_t>(be64toh(v)); }
    case 4: { uint32_t v; std::memcpy(&v, data, 4); return static_cast<int32_t>(be32toh(v)); }
    case 2: { uint16_t v; std::memcpy(&v, data, 2); return static_cast<int16_t>(be16toh(v)); }
    case 1: return data[0] != 0;
    default: return 0;  // NULL
  }
}

int Result::affected() const {
  const char* n = PQcmdTuples(result_.get());
  return n && *n ? std::atoi(n) : 0;
}

void check_conninfo(const std::string& conninfo) {
  char* error = nullptr;
  PQconninfoOption* options = PQconninfoParse(conninfo.c_str(), &error);
  if (!options) {
    const std::string message = trimmed(error ? error : "out of memory");
    PQfreemem(error);
    fail(ErrorCode::kInvalidArgument, "job_store: not a valid PostgreSQL connection string: {}", message);
  }
  bool has_password = false;
  for (PQconninfoOption* o = options; o->keyword; ++o)
    if (std::strcmp(o->keyword, "password") == 0 && o->val && *o->val) has_password = true;
  PQconninfoFree(options);
  if (has_password)
    fail(ErrorCode::kInvalidArgument,
         "job_store: the connection string carries a password, which would show in process "
         "listings and logs; put it in the file named by job_store_password_file, or in "
         "PGPASSWORD / PGPASSFILE");
}

Connection::Connection(const ConnectOptions& options) : options_(options) {
  // Keywords later in the list win: the defaults come before the connection string (which may
  // override them), the password after it.
  std::vector<const char*> keys = {"connect_timeout", "application_name", "dbname"};
  std::vector<const char*> values = {"5", "articulate3d-server", options_.conninfo.c_str()};
  if (!options_.password.empty()) {
    keys.push_back("password");
    values.push_back(options_.password.c_str());
  }
  keys.push_back(nullptr);
  values.push_back(nullptr);
  conn_ = PQconnectdbParams(keys.data(), values.data(), /*expand_dbname=*/1);
  if (!conn_) fail(ErrorCode::kResourceExhausted, "job_store: libpq is out of memory");
  if (PQstatus(conn_) != CONNECTION_OK) {
    const std::string message = trimmed(PQerrorMessage(conn_));
    PQfinish(conn_);
    conn_ = nullptr;
    // Refused credentials or a missing database stay refused; a server that is not up may come.
    const bool refused = message.find("authentication failed") != std::string::npos ||
                         message.find("password") != std::string::npos ||
                         message.find("does not exist") != std::string::npos;
    fail(refused ? ErrorCode::kFailedPrecondition : ErrorCode::kUnavailable,
         "job_store: cannot connect to PostgreSQL: {}", message);
  }
  PQsetNoticeProcessor(conn_, log_notice, nullptr);
  configure();
}

// The store's reads and writes are short statements: a stuck lock must not hang a worker. The
// server's NOTICEs ("relation … already exists, skipping") are not worth a line on stderr.
void Connection::configure() {
  exec("SET lock_timeout = '30s'", {}, "setting lock_timeout");
  exec("SET client_min_messages = warning", {}, "setting client_min_messages");
}

Connection::~Connection() {
  if (conn_) PQfinish(conn_);
}

bool Connection::broken() const { return !conn_ || suspect_ || PQstatus(conn_) != CONNECTION_OK; }

void Connection::reset() {
  PQreset(conn_);
  suspect_ = PQstatus(conn_) != CONNECTION_OK;
  if (PQstatus(conn_) != CONNECTION_OK)
    fail(ErrorCode::kUnavailable, "job store PostgreSQL {}: cannot reconnect: {}", where(),
         trimmed(PQerrorMessage(conn_)));
  configure();
  spdlog::info("job store PostgreSQL {}: reconnected", where());
}

std::string Connection::where() const {
  if (!conn_) return "(not connected)";
  return fmt::format("{}:{}/{}", PQhost(conn_), PQport(conn_), PQdb(conn_));
}

Result Connection::exec(const char* sql, const Params& params, const char* what) {
  const std::vector<const char*> values = params.pointers();
  Result result(PQexecParams(conn_, sql, params.size(), params.types().data(), values.data(),
                             params.lengths().data(), params.formats().data(), /*binary=*/1));
  check(result, what ? what : sql);
  return result;
}

// PQexec returns the last statement's result; an error stops the script there and is that result.
void Connection::exec_script(const char* sql, const char* what) { check(Result(PQexec(conn_, sql)), what); }

void Connection::check(const Result& result, const char* what) {
  PGresult* raw = result.raw();
  const ExecStatusType status = raw ? PQresultStatus(raw) : PGRES_FATAL_ERROR;
  if (status == PGRES_COMMAND_OK || status == PGRES_TUPLES_OK) return;
  const char* state = raw ? PQresultErrorField(raw, PG_DIAG_SQLSTATE) : nullptr;
  // The primary message without libpq's "ERROR:  " prefix; libpq's own errors have none.
  const char* primary = raw ? PQresultErrorField(raw, PG_DIAG_MESSAGE_PRIMARY) : nullptr;
  const std::string message = trimmed(primary ? primary : raw ? PQresultErrorMessage(raw) : PQerrorMessage(conn_));
  const bool lost = PQstatus(conn_) != CONNECTION_OK || !state;
  if (lost) suspect_ = true;  // reconnected before its next use
  fail(classify(state ? state : "", lost), "job store PostgreSQL {}: {} failed: {}{}{}", where(), what,
       lost ? "the connection to the server was lost: " : "", message,
       state ? fmt::format(" (SQLSTATE {})", state) : "");
}

Pool::Pool(const ConnectOptions& options, int size) {
  for (int i = 0; i < size; ++i) {
    connections_.push_back(std::make_unique<Connection>(options));
    free_.push_back(connections_.back().get());
  }
  where_ = connections_.front()->where();
}

Pool::~Pool() = default;

void Pool::with(const std::function<void(Connection&)>& body) {
  Connection* c = nullptr;
  {
    std::unique_lock lock(mu_);
    available_.wait(lock, [&] { return !free_.empty(); });
    c = free_.back();
    free_.pop_back();
  }
  struct Release {
    Pool& pool;
    Connection* c;
    ~Release() {
      {
        std::lock_guard lock(pool.mu_);
        pool.free_.push_back(c);
      }
      pool.available_.notify_one();
    }
  } release{*this, c};
  if (c->broken()) c->reset();
  body(*c);
}

void Pool::transaction(const std::function<void(Connection&)>& body) {
  with([&](Connection& c) {
    c.exec("BEGIN");
    try {
      body(c);
      c.exec("COMMIT");
    } catch (...) {
      if (!c.broken()) {
        try {
          c.exec("ROLLBACK");
        } catch (const Error&) {
          // The error being reported is the one that matters.
        }
      }
      throw;
    }
  });
}

}  // namespace a3d::server::pg
