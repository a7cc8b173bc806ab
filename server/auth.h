// Bearer-token authorisation. Tokens come from a file ("TOKEN SCOPE[,SCOPE]" lines, '#' comments)
// and/or an inline list ("TOKEN=SCOPE,SCOPE;..."). Scopes: read (jobs, results, server info),
// run (stage RPCs, uploads, cancelling), admin (everything). With no token configured, auth is
// off. Health and reflection are never authenticated (probes must work without secrets).
// Each token is a principal that owns the jobs it creates (see Caller).
#pragma once

#include <map>
#include <set>
#include <string>

#include "core/error.h"

namespace a3d::server {

enum class Scope { kRead, kRun, kAdmin };

// Who makes a call. A job belongs to the principal that created it; other principals see
// NOT_FOUND for it unless they hold the admin scope. With auth off every caller is the same
// anonymous principal (""), and jobs without an owner are everyone's.
struct Caller {
  std::string principal;  // "t-" + the first 16 hex digits of the token's SHA-256; "" = anonymous
  bool admin = false;
  bool sees(const std::string& owner) const { return admin || owner.empty() || owner == principal; }
};

struct AuthDecision {
  enum class Outcome { kAllowed, kUnauthenticated, kPermissionDenied } outcome;
  std::string message;
  Caller caller;
};

class Authorizer {
 public:
  Authorizer() = default;
  // Throws kInvalidArgument naming the file line or entry that is malformed.
  static Authorizer from_config(const std::string& tokens_file, const std::string& inline_tokens);

  bool enabled() const { return !tokens_.empty(); }
  // `authorization` is the request's "authorization" metadata value ("" if absent).
  AuthDecision check(const std::string& authorization, Scope needed) const;

 private:
  void add(const std::string& token, const std::string& scopes, const std::string& where);
  std::map<std::string, std::set<Scope>> tokens_;
};

}  // namespace a3d::server
