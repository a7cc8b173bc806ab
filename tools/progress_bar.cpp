#include "progress_bar.h"

#include <algorithm>
#include <unistd.h>

#include <fmt/format.h>

namespace a3d::tools {

std::string format_seconds(double s) {
  if (s < 0) return "?";
  if (s < 60) return fmt::format("{:.1f}s", s);
  const int total = static_cast<int>(s + 0.5);
  if (total < 3600) return fmt::format("{}m{:02d}s", total / 60, total % 60);
  return fmt::format("{}h{:02d}m", total / 3600, (total / 60) % 60);
}

ProgressBar::ProgressBar(std::FILE* out) : ProgressBar(out, ::isatty(::fileno(out)) == 1) {}
ProgressBar::ProgressBar(std::FILE* out, bool terminal) : out_(out), tty_(terminal) {}
ProgressBar::~ProgressBar() { finish(); }

void ProgressBar::update(const std::string& stage, int step, int total, double elapsed_s, double eta_s) {
  const double fraction = total > 0 ? std::clamp(static_cast<double>(step) / total, 0.0, 1.0) : 0.0;
  if (!tty_) {
    // A stage without a known total prints once; one with a total once per tenth it reaches.
    const int tenth = total > 0 ? static_cast<int>(10 * fraction + 1e-9) : 0;
    if (stage == plain_stage_ && tenth <= plain_tenth_) return;
    plain_stage_ = stage;
    plain_tenth_ = tenth;
  }
  constexpr int kWidth = 30;
  const int filled = static_cast<int>(fraction * kWidth + 0.5);
  const std::string bar = std::string(filled, '#') + std::string(kWidth - filled, '.');
  const std::string counts = total > 0 ? fmt::format("{}/{}", step, total) : fmt::format("{}", step);
  const std::string line = fmt::format("{:<12} [{}] {:>3.0f}% {:>9}  elapsed {}  ETA {}", stage, bar,
                                       100 * fraction, counts, format_seconds(elapsed_s),
                                       format_seconds(eta_s));
  if (tty_) {
    std::fprintf(out_, "\r\033[K%s", line.c_str());
    drawn_ = true;
  } else {
    std::fprintf(out_, "%s\n", line.c_str());
  }
  std::fflush(out_);
}

void ProgressBar::note(const std::string& line) {
  if (tty_ && drawn_) std::fprintf(out_, "\r\033[K");
  std::fprintf(out_, "%s\n", line.c_str());
  drawn_ = false;
  std::fflush(out_);
}

void ProgressBar::finish() {
  if (tty_ && drawn_) std::fprintf(out_, "\n");
  drawn_ = false;
  std::fflush(out_);
}

}  // namespace a3d::tools
