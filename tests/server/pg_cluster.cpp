#include "pg_cluster.h"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <pwd.h>
#include <unistd.h>

#include "server/pg.h"

namespace a3d::test {
namespace fs = std::filesystem;
namespace {

constexpr const char* kUser = "a3d";
constexpr const char* kPassword = "a3d-test-password";

std::string capture(const std::string& command) {
  std::string out;
  if (FILE* p = ::popen(command.c_str(), "r")) {
    char buffer[512];
    while (std::fgets(buffer, sizeof buffer, p)) out += buffer;
    ::pclose(p);
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == ' ')) out.pop_back();
  return out;
}

// The server binaries: pg_config's bindir (libpq-dev), else the newest /usr/lib/postgresql/N.
std::string find_bindir() {
  const std::string configured = capture("pg_config --bindir 2>/dev/null");
  if (!configured.empty() && fs::exists(configured + "/initdb")) return configured;
  std::string best;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator("/usr/lib/postgresql", ec))
    if (fs::exists(entry.path() / "bin/initdb") && entry.path().string() > best) best = entry.path();
  if (best.empty())
    throw std::runtime_error("PostgreSQL test cluster: no initdb found (pg_config --bindir, "
                             "/usr/lib/postgresql/*/bin); install the postgresql package (scripts/setup)");
  return best + "/bin";
}

std::string tail_of(const std::string& path) {
  std::ifstream in(path);
  std::string all((std::istreambuf_iterator<char>(in)), {});
  return all.size() > 2000 ? all.substr(all.size() - 2000) : all;
}

}  // namespace

PgCluster::PgCluster() {
  bin_ = find_bindir();
  // Short: the socket path (dir + "/.s.PGSQL.5432") must fit in sun_path's 108 bytes.
  char pattern[] = "/tmp/a3d-pg-XXXXXX";
  if (!::mkdtemp(pattern)) throw std::runtime_error("PostgreSQL test cluster: mkdtemp failed");
  dir_ = pattern;
  password_file_ = dir_ + "/password";
  std::ofstream(password_file_) << kPassword << "\n";
  if (::geteuid() == 0) {
    // The server will not run as root; the postgres user comes with postgresql-common.
    const passwd* pw = ::getpwnam("postgres");
    if (!pw)
      throw std::runtime_error("PostgreSQL test cluster: running as root, and there is no 'postgres' "
                               "user to run the server as (install the postgresql package: scripts/setup)");
    server_user_ = "postgres";
    if (::chown(dir_.c_str(), pw->pw_uid, pw->pw_gid) != 0 ||
        ::chown(password_file_.c_str(), pw->pw_uid, pw->pw_gid) != 0)
      throw std::runtime_error("PostgreSQL test cluster: cannot hand " + dir_ + " to the postgres user");
  }
  run(bin_ + "/initdb -D " + dir_ + "/data -U " + kUser + " --pwfile=" + password_file_ +
          " --auth=scram-sha-256 -E UTF8 --locale=C --no-sync > " + dir_ + "/initdb.log 2>&1",
      "initdb");
  start();
}

PgCluster::~PgCluster() {
  try {
    stop();
  } catch (const std::exception&) {
    // The directory goes all the same; a server still running would only hold its sockets.
  }
  std::error_code ec;
  fs::remove_all(dir_, ec);
}

std::string PgCluster::as_server_user(const std::string& command) const {
  // cd: the server user may not enter this process's working directory.
  const std::string in_dir = "cd " + dir_ + " && " + command;
  if (server_user_.empty()) return in_dir;
  // setpriv rather than su/runuser: no PAM session, which a bare chroot may not have set up.
  return "setpriv --reuid=" + server_user_ + " --regid=" + server_user_ + " --init-groups sh -c '" +
         in_dir + "'";
}

void PgCluster::run(const std::string& command, const std::string& what) const {
  const int rc = std::system(as_server_user(command).c_str());
  if (rc != 0) {
    std::ostringstream message;
    message << "PostgreSQL test cluster: " << what << " failed (status " << rc << ")";
    for (const char* log : {"/initdb.log", "/server.log"})
      if (fs::exists(dir_ + log)) message << "\n--- " << log << ":\n" << tail_of(dir_ + log);
    throw std::runtime_error(message.str());
  }
}

void PgCluster::start() {
  // Unix socket in the cluster's directory only: nothing listens on the network. fsync off: a
  // test database need not survive a power loss, and the tests run faster.
  run(bin_ + "/pg_ctl -D " + dir_ + "/data -l " + dir_ + "/server.log -w -t 60 -o \"" +
          "-c listen_addresses= -c unix_socket_directories=" + dir_ +
          " -c port=5432 -c fsync=off -c max_connections=200 -c dynamic_shared_memory_type=mmap\" start"
          " > /dev/null",
      "starting the server (pg_ctl start)");
  running_ = true;
}

void PgCluster::stop() {
  if (!running_) return;
  running_ = false;
  run(bin_ + "/pg_ctl -D " + dir_ + "/data -m immediate -w -t 60 stop > /dev/null",
      "stopping the server (pg_ctl stop)");
}

std::string PgCluster::uri(const std::string& db) const {
  return "postgresql:///" + db + "?host=" + dir_ + "&port=5432&user=" + kUser;
}

std::string PgCluster::create_database() {
  const std::string name = "t" + std::to_string(++databases_);
  server::pg::Connection admin({uri(), kPassword});
  admin.exec(("CREATE DATABASE " + name).c_str(), {}, "creating a test database");
  return uri(name);
}
}  // namespace a3d::test
