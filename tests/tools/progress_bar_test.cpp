// The progress display off a terminal (a pipe, a CI log): one line per stage and per tenth of a
// stage's steps, whatever the event rate; on a terminal, one line redrawn in place.
#include <algorithm>
#include <cstdio>
#include <string>

#include <gtest/gtest.h>

#include "tools/progress_bar.h"

namespace a3d::tools {
namespace {

std::string contents(std::FILE* f) {
  std::fflush(f);
  std::rewind(f);
  std::string out;
  char buffer[4096];
  size_t n;
  while ((n = std::fread(buffer, 1, sizeof buffer, f)) > 0) out.append(buffer, n);
  return out;
}

int count(const std::string& text, char c) { return static_cast<int>(std::count(text.begin(), text.end(), c)); }

TEST(ProgressBar, OffATerminalPrintsOneLinePerStageAndTenth) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    ProgressBar bar(f, false);
    for (int step = 1; step <= 500; ++step) bar.update("invert", step, 500, step * 0.1, 50 - step * 0.1);
    for (int step = 1; step <= 3; ++step) bar.update("decode", step, 3, 0, -1);
    for (int step = 0; step < 40; ++step) bar.update("solve", step, 0, 0, -1);  // no known total
    bar.note("job x: succeeded");
  }
  const std::string out = contents(f);
  std::fclose(f);
  EXPECT_EQ(count(out, '\r'), 0) << out;
  // invert: its start and tenths 1..10; decode: 1/3, 2/3, 3/3 are tenths 3, 6 and 10; solve
  // (no total): once; the note.
  EXPECT_EQ(count(out, '\n'), 11 + 3 + 1 + 1) << out;
  EXPECT_NE(out.find("100%   500/500"), std::string::npos) << out;
}

TEST(ProgressBar, OnATerminalRedrawsOneLine) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    ProgressBar bar(f, true);
    for (int step = 1; step <= 50; ++step) bar.update("invert", step, 50, 0, -1);
  }
  const std::string out = contents(f);
  std::fclose(f);
  EXPECT_EQ(count(out, '\r'), 50);
  EXPECT_EQ(count(out, '\n'), 1);  // finish() ends the bar's line
}

TEST(ProgressBar, FormatsSeconds) {
  EXPECT_EQ(format_seconds(-1), "?");
  EXPECT_EQ(format_seconds(12.34), "12.3s");
  EXPECT_EQ(format_seconds(125), "2m05s");
  EXPECT_EQ(format_seconds(7300), "2h01m");
}

}  // namespace
}  // namespace a3d::tools
