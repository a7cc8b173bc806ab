#include "args.h"

#include <cmath>
#include <cstdlib>
#include <iterator>

#include "core/bool_word.h"
#include "core/error.h"

namespace a3d::tools {

Args::Args(const std::vector<std::string>& argv, std::set<std::string> flags) : flags_(std::move(flags)) {
  for (size_t i = 0; i < argv.size(); ++i) {
    const std::string& a = argv[i];
    if (a == "--help" || a == "-h") {
      help_ = true;
      continue;
    }
    if (a.rfind("--", 0) != 0 || a.size() == 2) {
      positional_.push_back(a);
      continue;
    }
    std::string name = a.substr(2), value;
    const auto eq = name.find('=');
    const bool inline_value = eq != std::string::npos;
    if (inline_value) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
    }
    // --no-NAME clears the flag NAME (unless no-NAME is itself the flag, as in --no-lighting).
    if (!flags_.count(name) && name.rfind("no-", 0) == 0 && flags_.count(name.substr(3))) {
      if (inline_value) invalid_argument("option --{} takes no value", name);
      options_.emplace(name.substr(3), "false");
      continue;
    }
    if (flags_.count(name)) {
      if (inline_value) {
        const std::optional<bool> on = parse_bool_word(value);
        if (!on) invalid_argument("option --{}: '{}' is not true or false", name, value);
        value = *on ? "true" : "false";
      } else if (i + 1 < argv.size() && (argv[i + 1] == "true" || argv[i + 1] == "false")) {
        // Only these two words: a positional "1" or "yes" after a flag stays a positional.
        value = argv[++i];
      } else {
        value = "true";
      }
    } else if (!inline_value) {
      // `--mesh --help` asks for help; it does not give --mesh the value "--help".
      if (i + 1 < argv.size() && (argv[i + 1] == "--help" || argv[i + 1] == "-h")) continue;
      if (i + 1 >= argv.size()) invalid_argument("option --{} needs a value", name);
      value = argv[++i];
    }
    options_.emplace(name, value);
  }
}

bool Args::has(const std::string& name) const {
  if (!flags_.count(name)) return options_.count(name) > 0;
  const auto [lo, hi] = options_.equal_range(name);
  return lo != hi && std::prev(hi)->second == "true";
}

std::string Args::get(const std::string& name, const std::string& fallback) const {
  auto it = options_.find(name);
  return it == options_.end() ? fallback : it->second;
}

std::string Args::require(const std::string& name) const {
  auto it = options_.find(name);
  if (it == options_.end()) invalid_argument("missing required option --{}", name);
  return it->second;
}

int Args::get_int(const std::string& name, int fallback) const {
  if (!has(name)) return fallback;
  const std::string v = get(name, "");
  char* end = nullptr;
  long x = std::strtol(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0') invalid_argument("option --{}: '{}' is not an integer", name, v);
  return static_cast<int>(x);
}

double Args::get_double(const std::string& name, double fallback) const {
  if (!has(name)) return fallback;
  const std::string v = get(name, "");
  char* end = nullptr;
  double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0') invalid_argument("option --{}: '{}' is not a number", name, v);
  return x;
}

std::vector<std::string> Args::get_all(const std::string& name) const {
  std::vector<std::string> out;
  auto [lo, hi] = options_.equal_range(name);
  for (auto it = lo; it != hi; ++it) out.push_back(it->second);
  return out;
}

void Args::allow_only(const std::set<std::string>& known) const {
  if (help_) {
    HelpRequested help;
    for (const std::string& name : known)
      if (name != "help") help.options.push_back(flags_.count(name) ? "--" + name : "--" + name + " VALUE");
    throw help;
  }
  for (const auto& [name, value] : options_)
    if (!known.count(name)) invalid_argument("unknown option --{}", name);
}

std::string help_text(const std::string& usage, const std::string& summary, const HelpRequested& help) {
  std::string out = "usage: " + usage + "\n" + summary + "\n";
  if (!help.options.empty()) {
    out += "\noptions (flags also take --no-NAME and --NAME=true|false):\n";
    for (const std::string& option : help.options) out += "  " + option + "\n";
  }
  return out;
}

ClipAt parse_clip_at(const std::string& name, const std::string& value, bool seconds_required) {
  const auto at = value.rfind('@');
  if (at == std::string::npos) {
    if (seconds_required || value.empty()) invalid_argument("option --{}: '{}' must be clip@seconds", name, value);
    return {value, std::nullopt};
  }
  const std::string seconds = value.substr(at + 1);
  char* end = nullptr;
  const float t = std::strtof(seconds.c_str(), &end);
  if (at == 0 || seconds.empty() || *end != '\0' || !std::isfinite(t))
    invalid_argument("option --{}: '{}' must be clip@seconds", name, value);
  return {value.substr(0, at), t};
}

}  // namespace a3d::tools
