// A small command-line parser for the tools and the CLI: `--key value`, `--key=value`, flags and
// positionals. A flag is true with `--flag`, `--flag=WORD` or `--flag true|false` sets it
// (core/bool_word.h), `--no-flag` clears it. `--help` / `-h` is understood by every command:
// allow_only then throws HelpRequested listing the command's options instead of checking them.
// Unknown or malformed options are errors that name the option.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace a3d::tools {

// What allow_only throws when --help was given: the command's options, "--name VALUE" or "--name"
// (a flag), in order. The program prints them with its usage line and exits 0.
struct HelpRequested {
  std::vector<std::string> options;
};

class Args {
 public:
  // `flags` are options that take no value; every other `--name` takes the next argument.
  Args(const std::vector<std::string>& argv, std::set<std::string> flags = {});

  // A flag: whether it is set (the last spelling wins). Another option: whether it was given.
  bool has(const std::string& name) const;
  bool help() const { return help_; }
  std::string get(const std::string& name, const std::string& fallback) const;
  std::string require(const std::string& name) const;
  int get_int(const std::string& name, int fallback) const;
  double get_double(const std::string& name, double fallback) const;
  std::vector<std::string> get_all(const std::string& name) const;  // repeated options
  const std::vector<std::string>& positional() const { return positional_; }
  // Fails naming the first option not in `known` (typos should not be silently ignored); with
  // --help, throws HelpRequested listing `known` instead.
  void allow_only(const std::set<std::string>& known) const;

 private:
  std::multimap<std::string, std::string> options_;
  std::set<std::string> flags_;
  std::vector<std::string> positional_;
  bool help_ = false;
};

// The text a program prints for HelpRequested: "usage: <usage>\n<summary>\n\noptions:\n  --a VALUE\n..."
std::string help_text(const std::string& usage, const std::string& summary, const HelpRequested& help);

// A "clip@seconds" option value (option --`name`); with seconds_required false a bare "clip" is
// accepted and seconds stays empty. A malformed value fails naming the option.
struct ClipAt {
  std::string clip;
  std::optional<float> seconds;
};
ClipAt parse_clip_at(const std::string& name, const std::string& value, bool seconds_required);

}  // namespace a3d::tools
