// Exit codes of the `articulate3d` CLI, stable for scripts (documented in `articulate3d --help`).
#pragma once

#include <grpcpp/support/status.h>

namespace a3d::client {

enum ExitCode : int {
  kOk = 0,
  kFailed = 1,             // the job failed, or an internal error
  kUsage = 2,              // bad command line or INVALID_ARGUMENT from the server
  kNotFound = 3,           // job, asset or result not found
  kUnavailable = 4,        // server unreachable, draining, stage not serving, job interrupted
  kRetryLater = 5,         // RESOURCE_EXHAUSTED: queue full (see the retry hint), disk full or over the data quota
  kDeadlineExceeded = 6,
  kCancelled = 7,
  kAuth = 8,               // UNAUTHENTICATED / PERMISSION_DENIED
  kFailedPrecondition = 9, // ALREADY_EXISTS (the job id names a different request), no result yet
};

inline int exit_code(const grpc::Status& status) {
  switch (status.error_code()) {
    case grpc::StatusCode::OK: return kOk;
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::OUT_OF_RANGE: return kUsage;
    case grpc::StatusCode::NOT_FOUND: return kNotFound;
    case grpc::StatusCode::UNAVAILABLE: return kUnavailable;
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return kRetryLater;
    case grpc::StatusCode::DEADLINE_EXCEEDED: return kDeadlineExceeded;
    case grpc::StatusCode::CANCELLED: return kCancelled;
    case grpc::StatusCode::UNAUTHENTICATED:
    case grpc::StatusCode::PERMISSION_DENIED: return kAuth;
    case grpc::StatusCode::ALREADY_EXISTS:
    case grpc::StatusCode::FAILED_PRECONDITION: return kFailedPrecondition;
    default: return kFailed;
  }
}

}  // namespace a3d::client
