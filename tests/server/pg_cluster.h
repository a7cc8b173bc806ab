// A throw-away PostgreSQL cluster from Debian's server packages, for the tests of the shared job
// store: initdb + pg_ctl in a temp directory, listening on a Unix socket there only, password
// authentication (scram-sha-256), removed on destruction. PostgreSQL refuses to run as root, so
// under root (CI's chroot) the server runs as the `postgres` system user (setpriv).
//
// Nothing is skipped: when the cluster cannot start, the constructor throws std::runtime_error
// saying why (with the tail of the server's log), and the test that needed it fails.
#pragma once

#include <string>

namespace a3d::test {

class PgCluster {
 public:
  PgCluster();
  ~PgCluster();
  PgCluster(const PgCluster&) = delete;
  PgCluster& operator=(const PgCluster&) = delete;

  // postgresql:// URI of database `db` (no password in it).
  std::string uri(const std::string& db = "postgres") const;
  // A file holding the password of the cluster's user.
  const std::string& password_file() const { return password_file_; }
  // A new empty database; returns its URI.
  std::string create_database();
  // Stops (immediate: like a crash of the database) and starts the server again.
  void stop();
  void start();
  // The directory of the socket; a URI with another directory reaches no server.
  const std::string& dir() const { return dir_; }

 private:
  void run(const std::string& command, const std::string& what) const;
  std::string as_server_user(const std::string& command) const;

  std::string dir_;
  std::string bin_;
  std::string password_file_;
  std::string server_user_;  // "" = this process's user
  int databases_ = 0;
  bool running_ = false;
};

}  // namespace a3d::test
