// The progress display of the CLI and the tool: a one-line bar (stage, step/total, elapsed, ETA)
// redrawn in place when the output is a terminal; otherwise (a pipe, a CI log) one plain line
// when the stage changes and when the stage passes another tenth of its steps, never hundreds
// of carriage-return updates.
#pragma once

#include <cstdio>
#include <string>

namespace a3d::tools {

class ProgressBar {
 public:
  explicit ProgressBar(std::FILE* out = stderr);
  ProgressBar(std::FILE* out, bool terminal);  // for tests: the terminal decision made by the caller
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;
  void update(const std::string& stage, int step, int total, double elapsed_s, double eta_s);
  void note(const std::string& line);  // a line above the bar (state changes)
  void finish();

 private:
  std::FILE* out_;
  bool tty_;
  bool drawn_ = false;
  std::string plain_stage_;  // the stage and tenth of the last plain line
  int plain_tenth_ = -1;
};

std::string format_seconds(double seconds);

}  // namespace a3d::tools
