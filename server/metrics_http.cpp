// The /metrics endpoint, in its own translation unit because httplib.h is a large header.
#include <thread>

#include <httplib.h>

#include "core/error.h"
#include "server/metrics.h"

namespace a3d::server {
namespace {
constexpr size_t kMetricsThreads = 16;
}  // namespace

struct MetricsHttpServer::Impl {
  httplib::Server http;
  std::thread thread;
};

MetricsHttpServer::MetricsHttpServer(const Metrics& metrics, const std::string& address)
    : impl_(new Impl) {
  // cpp-httplib gives each connection a pool thread for as long as it stays open, and by default
  // waits 5 s for a silent client and 5 s between keep-alive requests, on 8 threads: 8 idle
  // connections stalled a scrape for seconds, 16 blocked it. A scrape is one short request, so a
  // connection gets 1 s to send it and is closed after answering, and the pool is larger.
  impl_->http.new_task_queue = [] { return new httplib::ThreadPool(kMetricsThreads); };
  impl_->http.set_read_timeout(1, 0);
  impl_->http.set_write_timeout(5, 0);
  impl_->http.set_keep_alive_max_count(1);
  impl_->http.set_keep_alive_timeout(1);
  impl_->http.Get("/metrics", [&metrics](const httplib::Request&, httplib::Response& response) {
    response.set_content(metrics.render(), "text/plain; version=0.0.4");
  });
  const auto colon = address.rfind(':');
  const std::string host = address.substr(0, colon);
  const int port = std::stoi(address.substr(colon + 1));
  port_ = port == 0 ? impl_->http.bind_to_any_port(host) : (impl_->http.bind_to_port(host, port) ? port : -1);
  if (port_ <= 0) {
    delete impl_;
    fail(ErrorCode::kFailedPrecondition, "metrics_listen: cannot bind '{}'", address);
  }
  impl_->thread = std::thread([this] { impl_->http.listen_after_bind(); });
}

MetricsHttpServer::~MetricsHttpServer() {
  impl_->http.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
  delete impl_;
}

}  // namespace a3d::server
