#include "server/auth.h"

#include <fstream>
#include <sstream>

#include "server/asset_store.h"

namespace a3d::server {
namespace {

const char* scope_name(Scope s) {
  switch (s) {
    case Scope::kRead: return "read";
    case Scope::kRun: return "run";
    case Scope::kAdmin: return "admin";
  }
  return "?";
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return {};
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

// Constant-time comparison, so that response timing does not leak how much of a token matched.
bool same(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

void Authorizer::add(const std::string& token, const std::string& scopes, const std::string& where) {
  if (token.size() < 8) invalid_argument("{}: tokens must be at least 8 characters", where);
  std::set<Scope>& set = tokens_[token];
  std::stringstream list(scopes);
  std::string scope;
  while (std::getline(list, scope, ',')) {
    scope = trim(scope);
    if (scope == "read") set.insert(Scope::kRead);
    else if (scope == "run") set.insert(Scope::kRun);
    else if (scope == "admin") set.insert(Scope::kAdmin);
    else invalid_argument("{}: unknown scope '{}' (read, run, admin)", where, scope);
  }
  if (set.empty()) invalid_argument("{}: a token needs at least one scope", where);
}

Authorizer Authorizer::from_config(const std::string& tokens_file, const std::string& inline_tokens) {
  Authorizer auth;
  if (!tokens_file.empty()) {
    std::ifstream in(tokens_file);
    if (!in) invalid_argument("auth_tokens_file '{}' cannot be read", tokens_file);
    std::string line;
    for (int number = 1; std::getline(in, line); ++number) {
      line = trim(line.substr(0, line.find('#')));
      if (line.empty()) continue;
      std::istringstream fields(line);
      std::string token, scopes, extra;
      fields >> token >> scopes;
      if (scopes.empty() || (fields >> extra))
        invalid_argument("auth_tokens_file '{}' line {}: expected 'TOKEN SCOPE[,SCOPE]'",
                         tokens_file, number);
      auth.add(token, scopes, fmt::format("auth_tokens_file '{}' line {}", tokens_file, number));
    }
  }
  std::stringstream entries(inline_tokens);
  std::string entry;
  for (int index = 1; std::getline(entries, entry, ';'); ++index) {
    entry = trim(entry);
    if (entry.empty()) continue;
    const auto eq = entry.find('=');
    if (eq == std::string::npos)
      invalid_argument("auth_tokens entry {}: expected 'TOKEN=SCOPE[,SCOPE]'", index);
    auth.add(trim(entry.substr(0, eq)), entry.substr(eq + 1), fmt::format("auth_tokens entry {}", index));
  }
  return auth;
}

AuthDecision Authorizer::check(const std::string& authorization, Scope needed) const {
  using O = AuthDecision::Outcome;
  if (!enabled()) return {O::kAllowed, {}, {}};
  static const std::string kPrefix = "Bearer ";
  if (authorization.empty())
    return {O::kUnauthenticated, "missing 'authorization: Bearer <token>' metadata"};
  if (authorization.compare(0, kPrefix.size(), kPrefix) != 0)
    return {O::kUnauthenticated, "the authorization metadata is not a Bearer token"};
  const std::string token = trim(authorization.substr(kPrefix.size()));
  const std::set<Scope>* scopes = nullptr;
  for (const auto& [known, s] : tokens_)
    if (same(known, token)) scopes = &s;
  if (!scopes) return {O::kUnauthenticated, "the bearer token is not valid", {}};
  // The principal is derived from the token, so that the store never holds a token itself.
  const Caller caller{"t-" + sha256_hex(token).substr(0, 16), scopes->count(Scope::kAdmin) > 0};
  if (scopes->count(Scope::kAdmin) || scopes->count(needed)) return {O::kAllowed, {}, caller};
  // run implies read: a client that may start jobs may also watch them.
  if (needed == Scope::kRead && scopes->count(Scope::kRun)) return {O::kAllowed, {}, caller};
  return {O::kPermissionDenied,
          fmt::format("the token lacks the '{}' scope this call needs", scope_name(needed)), {}};
}

}  // namespace a3d::server
