// The one error type of the library. Every stage throws a3d::Error with a code and a message that
// names the problem in context ("joint 12 'tail_02': inverse bind matrix is singular"); the server
// maps the code to a gRPC status, the tools to an exit code.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

#include <fmt/format.h>

namespace a3d {

enum class ErrorCode {
  kInvalidArgument,     // the caller's input is wrong (bad glTF, NaN camera, unknown joint name)
  kNotFound,            // a file, model, job or key that should exist does not
  kFailedPrecondition,  // the system is not in a state to do this (no Vulkan device, model not loaded)
  kAlreadyExists,       // a name the caller chose is taken (a job id bound to another request)
  kResourceExhausted,   // a limit or a queue is full
  kCancelled,           // a cancellation token fired
  kDeadlineExceeded,    // a time limit passed
  kUnavailable,         // a capability is not serving
  kInternal,            // a bug or an unexpected failure of a dependency
};

std::string_view to_string(ErrorCode code);

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const { return code_; }

 private:
  ErrorCode code_;
};

// Shorthands: throw a3d::invalid_argument("view {}: size {} exceeds the limit {}", v, s, lim);
template <typename... Args>
[[noreturn]] void fail(ErrorCode code, fmt::format_string<Args...> f, Args&&... args) {
  throw Error(code, fmt::format(f, std::forward<Args>(args)...));
}
template <typename... Args>
[[noreturn]] void invalid_argument(fmt::format_string<Args...> f, Args&&... args) {
  throw Error(ErrorCode::kInvalidArgument, fmt::format(f, std::forward<Args>(args)...));
}
template <typename... Args>
[[noreturn]] void not_found(fmt::format_string<Args...> f, Args&&... args) {
  throw Error(ErrorCode::kNotFound, fmt::format(f, std::forward<Args>(args)...));
}
template <typename... Args>
[[noreturn]] void internal_error(fmt::format_string<Args...> f, Args&&... args) {
  throw Error(ErrorCode::kInternal, fmt::format(f, std::forward<Args>(args)...));
}

// Adds context to an error travelling up: rethrows with "<context>: <message>", same code.
[[noreturn]] void rethrow_with_context(const Error& e, std::string_view context);

}  // namespace a3d
