// A real articulate3d-server process on 127.0.0.1 for the integration tests: started with a port
// file (port 0), waited for until its health service says SERVING, stopped by signal. Every wait
// is bounded.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <thread>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "articulate3d/v1/articulate3d.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace a3d::test {

namespace pb = articulate3d::v1;

class ServerProcess {
 public:
  // `data_dir` is kept across restarts; `args` are extra flags.
  ServerProcess(std::string data_dir, std::vector<std::string> args);
  ~ServerProcess();

  // Caps every file the server writes at `bytes` (RLIMIT_FSIZE, SIGXFSZ ignored): writes past it
  // fail with EFBIG, as they would with ENOSPC on a full volume. 0 = no limit. Before start().
  void limit_file_size(int64_t bytes) { file_size_limit_ = bytes; }
  // Starts the process and waits (bounded) until it serves. Returns false if it exited early.
  bool start(bool wait_for_health = true);
  void signal(int sig);
  // Waits for the process to exit; returns its exit status (or -1 on timeout, after SIGKILL).
  int wait_exit(std::chrono::milliseconds timeout = std::chrono::seconds(40));
  bool running() const { return pid_ > 0; }
  int exit_code() const { return exit_code_; }
  pid_t pid() const { return pid_; }  // of a start() that found the process exited

  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  std::string log() const;  // its stderr so far

  std::shared_ptr<grpc::Channel> channel(
      std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials(),
      const std::string& target_name_override = "") const;
  std::unique_ptr<pb::Articulate3D::Stub> stub() const;

 private:
  std::string data_dir_;
  std::vector<std::string> args_;
  std::string port_file_, log_file_;
  pid_t pid_ = -1;
  int port_ = 0;
  int64_t file_size_limit_ = 0;
  int exit_code_ = -1;
};

std::string server_binary();

// Bounded poll: calls `done` every 10 ms until it returns true or `timeout` passes.
template <typename F>
bool eventually(F&& done, std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
  const auto until = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < until) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return done();
}

grpc::health::v1::HealthCheckResponse::ServingStatus health(const std::shared_ptr<grpc::Channel>& channel,
                                                             const std::string& service);

}  // namespace a3d::test
