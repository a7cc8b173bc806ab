// A thin layer over libpq for the PostgreSQL job store: parameters and results in binary format
// (bytea without escaping, integers as int8), failures classified by SQLSTATE into a3d::Error,
// and a small fixed pool of connections that reconnects after the server went away.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

typedef struct pg_conn PGconn;
typedef struct pg_result PGresult;

namespace a3d::server::pg {

// Binary parameters $1, $2 … of one statement.
class Params {
 public:
  Params& text(const std::string& value);
  Params& bytes(const std::string& value);
  Params& int8(int64_t value);

  int size() const { return static_cast<int>(values_.size()); }
  std::vector<const char*> pointers() const;
  const std::vector<int>& lengths() const { return lengths_; }
  const std::vector<int>& formats() const { return formats_; }
  const std::vector<unsigned>& types() const { return types_; }

 private:
  std::vector<std::string> values_;
  std::vector<int> lengths_, formats_;
  std::vector<unsigned> types_;
};

class Result {
 public:
  explicit Result(PGresult* result);
  int rows() const;
  bool null(int row, int col) const;
  std::string bytes(int row, int col) const;  // text and bytea columns
  int64_t int8(int row, int col) const;       // bigint, integer or boolean columns
  int affected() const;                       // rows an INSERT/UPDATE/DELETE touched
  PGresult* raw() const { return result_.get(); }

 private:
  std::shared_ptr<PGresult> result_;
};

// How to reach the database. The password never travels in `conninfo` (it would show in
// process listings and logs): it comes from `password_file`, or libpq's PGPASSWORD/PGPASSFILE.
struct ConnectOptions {
  std::string conninfo;
  std::string password;  // read from the password file; "" = libpq's own sources
};

// Rejects a connection string that carries a password or does not parse (kInvalidArgument
// naming job_store).
void check_conninfo(const std::string& conninfo);

class Connection {
 public:
  // Throws kFailedPrecondition (refused credentials, no such database) or kUnavailable (no
  // server) with libpq's message.
  explicit Connection(const ConnectOptions& options);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Runs one statement; throws a3d::Error classified by SQLSTATE, naming `what`.
  Result exec(const char* sql, const Params& params = {}, const char* what = nullptr);
  // Runs several ';'-separated statements without parameters (schema migrations).
  void exec_script(const char* sql, const char* what);
  // True when the server went away; the pool reconnects it before its next use.
  bool broken() const;
  // Reconnects; throws kUnavailable when the server still cannot be reached.
  void reset();
  // "host:port/db" for messages.
  std::string where() const;
  PGconn* raw() { return conn_; }

 private:
  // Throws the classified error of a failed statement.
  void check(const Result& result, const char* what);
  void configure();

  PGconn* conn_ = nullptr;
  ConnectOptions options_;
  bool suspect_ = false;  // a libpq error said the connection failed; reset before reuse
};

// A fixed set of connections shared by the store's callers.
class Pool {
 public:
  Pool(const ConnectOptions& options, int size);
  ~Pool();

  // Runs `body` on a free connection (waiting for one), reconnecting it first if it broke.
  void with(const std::function<void(Connection&)>& body);
  // Runs `body` inside BEGIN … COMMIT on one connection; any throw rolls back.
  void transaction(const std::function<void(Connection&)>& body);
  std::string where() const { return where_; }

 private:
  std::vector<std::unique_ptr<Connection>> connections_;
  std::vector<Connection*> free_;  // guarded by mu_
  std::mutex mu_;
  std::condition_variable available_;
  std::string where_;
};

}  // namespace a3d::server::pg
