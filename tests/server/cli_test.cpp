// The `articulate3d` CLI against a real server: output, --json events and the exit codes that
// scripts rely on.
#include <algorithm>
#include <filesystem>
#include <cstdio>
#include <sstream>
#include <sys/wait.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "server_process.h"
#include "support/test_support.h"

namespace a3d::test {
namespace {

struct CliRun {
  int exit_code = -1;
  std::string out;
};

CliRun cli(const std::string& arguments) {
  CliRun run;
  const std::string command = std::string(A3D_CLI_BINARY) + " " + arguments + " 2>/dev/null";
  FILE* pipe = ::popen(command.c_str(), "r");
  char buffer[4096];
  size_t n;
  while ((n = std::fread(buffer, 1, sizeof buffer, pipe)) > 0) run.out.append(buffer, n);
  const int status = ::pclose(pipe);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

// stdout and stderr together.
CliRun cli_all(const std::string& arguments) {
  CliRun run;
  const std::string command = std::string(A3D_CLI_BINARY) + " " + arguments + " 2>&1";
  FILE* pipe = ::popen(command.c_str(), "r");
  char buffer[4096];
  size_t n;
  while ((n = std::fread(buffer, 1, sizeof buffer, pipe)) > 0) run.out.append(buffer, n);
  const int status = ::pclose(pipe);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

size_t occurrences(const std::string& text, const std::string& what) {
  size_t count = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++count;
  return count;
}

// With no server, `job watch` says so once and exits 4 (unavailable), without resume attempts.
TEST(CliOffline, WatchSaysOnceItCannotConnect) {
  const CliRun run = cli_all("job watch some-job --after 3 --server 127.0.0.1:1");
  EXPECT_EQ(run.exit_code, 4) << run.out;
  EXPECT_EQ(occurrences(run.out, "cannot connect to the server at 127.0.0.1:1"), 1u) << run.out;
  EXPECT_EQ(occurrences(run.out, "resuming"), 0u) << run.out;
}

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = std::make_unique<ServerProcess>(temp_dir("a3d-cli"),
                                              std::vector<std::string>{"--diagnostics", "--light-workers", "1",
                                                                       "--max-queue", "1"});
    ASSERT_TRUE(server_->start()) << server_->log();
    at_ = " --server " + server_->address();
  }
  std::unique_ptr<ServerProcess> server_;
  std::string at_;
};

// --help on every command prints that command's options on stdout and exits 0, without trying
// to reach a server (127.0.0.1:1 has none).
TEST(CliHelp, EveryCommandPrintsItsOptions) {
  const std::vector<std::pair<std::string, std::string>> commands = {
      {"info", "--server"},        {"health", "--service"},     {"upload", "--token"},
      {"render", "--surface"},     {"generate", "--prompt"},    {"keypoints", "--image"},
      {"solve", "--max-iterations"}, {"articulate", "--target-clip"}, {"diagnose", "--step-ms"},
      {"job", "--after"}};
  for (const auto& [command, option] : commands) {
    const CliRun run = cli(command + " --help --server 127.0.0.1:1");
    EXPECT_EQ(run.exit_code, 0) << command << ": " << run.out;
    EXPECT_NE(run.out.find("usage: articulate3d " + command), std::string::npos) << run.out;
    EXPECT_NE(run.out.find(option), std::string::npos) << command << ": " << run.out;
  }
  EXPECT_EQ(cli("job watch --help").exit_code, 0);
  // Boolean flags take every spelling; a bad word is a usage error (2), not a connection attempt.
  EXPECT_EQ(cli("diagnose --json=maybe --server 127.0.0.1:1").exit_code, 2);
}

TEST_F(CliTest, DiagnoseJsonEventsAndJobCommands) {
  CliRun run = cli("diagnose --steps 4 --step-ms 1 --job-id cli-1 --json" + at_);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  std::istringstream lines(run.out);
  std::string line;
  int64_t expected = 1;
  std::string last_state;
  while (std::getline(lines, line)) {
    const auto event = nlohmann::json::parse(line);
    EXPECT_EQ(std::stoll(event["sequence"].get<std::string>()), expected++);
    EXPECT_EQ(event["job_id"], "cli-1");
    if (event.contains("state")) last_state = event["state"]["state"];
  }
  EXPECT_EQ(expected, 8);  // queued, running, 4 steps, succeeded
  EXPECT_EQ(last_state, "JOB_STATE_SUCCEEDED");

  CliRun get = cli("job get cli-1 --json" + at_);
  ASSERT_EQ(get.exit_code, 0);
  EXPECT_EQ(nlohmann::json::parse(get.out)["state"], "JOB_STATE_SUCCEEDED");
  CliRun list = cli("job list --state succeeded" + at_);
  EXPECT_EQ(list.exit_code, 0);
  EXPECT_NE(list.out.find("cli-1"), std::string::npos);
  // Re-sending the id re-attaches (same events, no new job).
  CliRun again = cli("diagnose --steps 4 --step-ms 1 --job-id cli-1 --json" + at_);
  EXPECT_EQ(again.exit_code, 0);
  EXPECT_EQ(again.out, run.out);
  CliRun watch = cli("job watch cli-1 --after 5 --json" + at_);
  EXPECT_EQ(watch.exit_code, 0);
  EXPECT_EQ(std::count(watch.out.begin(), watch.out.end(), '\n'), 2);
}

TEST_F(CliTest, ExitCodesScriptsCanRelyOn) {
  EXPECT_EQ(cli("job get no-such-job" + at_).exit_code, 3);
  EXPECT_EQ(cli("generate --prompt x --asset-sha " + std::string(64, 'a') + at_).exit_code, 4);
  EXPECT_EQ(cli("diagnose --steps 0" + at_).exit_code, 2);
  EXPECT_EQ(cli("diagnose --no-such-option 1" + at_).exit_code, 2);
  EXPECT_EQ(cli("diagnose --steps 2 --step-ms 1 --fail" + at_).exit_code, 1);
  EXPECT_EQ(cli("diagnose --steps 1000 --step-ms 20 --timeout 0.3" + at_).exit_code, 6);
  EXPECT_EQ(cli("info --server 127.0.0.1:1").exit_code, 4);
  EXPECT_EQ(cli("job result no-such-job" + at_).exit_code, 3);
  // Queue full: one running, one queued (max_queue 1), the next is refused.
  ASSERT_EQ(cli("diagnose --steps 1000 --step-ms 10 --job-id busy --detach --timeout 0.2" + at_).exit_code, 6);
  ASSERT_EQ(cli("diagnose --steps 1000 --step-ms 10 --job-id waiting --detach --timeout 0.2" + at_).exit_code, 6);
  EXPECT_EQ(cli("diagnose --steps 1" + at_).exit_code, 5);
  EXPECT_EQ(cli("job cancel busy" + at_).exit_code, 0);
  EXPECT_EQ(cli("health" + at_).exit_code, 0);
}

// --out of a real job: PNG images, not PPM.
TEST_F(CliTest, RenderOutWritesPngViews) {
  const std::string dir = temp_dir("a3d-cli-render");
  const CliRun run = cli("render --asset " + shared_path("assets/khronos/Fox.glb") + " --views 2 --size 64 --out " +
                         dir + at_);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  for (const char* f : {"view_00_color.png", "view_01_color.png", "view_00_mask.png", "result.pb"})
    EXPECT_TRUE(std::filesystem::is_regular_file(dir + "/" + f)) << f;
  EXPECT_FALSE(std::filesystem::exists(dir + "/view_00_color.ppm"));
}

// The keypoint method a job chose, and why, is in the CLI's output (not only in the result).
TEST_F(CliTest, ArticulateSaysWhichKeypointMethodRanAndWhy) {
  const CliRun run = cli_all("articulate --asset " + shared_path("assets/khronos/Fox.glb") +
                             " --views 4 --size 128 --target-clip Walk --target-time 0.4" + at_);
  ASSERT_EQ(run.exit_code, 0) << run.out;
  EXPECT_NE(run.out.find("keypoints: classical (auto: no SuperAnimal model and no feature extractor"),
            std::string::npos)
      << run.out;
}

}  // namespace
}  // namespace a3d::test
