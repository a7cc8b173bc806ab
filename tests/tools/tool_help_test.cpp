// `articulate3d-tool COMMAND --help` for every command: the command's options on stdout, exit 0,
// and nothing else done (before, `solve --help` said "option --help needs a value" and exited 2).
#include <cstdio>
#include <string>
#include <sys/wait.h>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

namespace {

std::pair<int, std::string> tool(const std::string& arguments) {
  const std::string command = std::string(A3D_TOOL_PATH) + " " + arguments + " 2>/dev/null";
  FILE* pipe = ::popen(command.c_str(), "r");
  std::string out;
  char buffer[4096];
  size_t n;
  while ((n = std::fread(buffer, 1, sizeof buffer, pipe)) > 0) out.append(buffer, n);
  const int status = ::pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

TEST(ToolHelp, EveryCommandPrintsItsOptions) {
  const std::vector<std::pair<std::string, std::string>> commands = {
      {"init-weights", "--config"}, {"run-module", "--module"},  {"generate", "--no-rewire"},
      {"render", "--fov"},          {"solve", "--correspondences"}, {"make-correspondences", "--outliers"},
      {"articulate", "--target-clip"}, {"make-sample", "--texture-size"}, {"inspect", "usage:"}};
  for (const auto& [command, option] : commands) {
    const auto [code, out] = tool(command + " --help");
    EXPECT_EQ(code, 0) << command << ": " << out;
    EXPECT_NE(out.find("usage: articulate3d-tool " + command), std::string::npos) << out;
    EXPECT_NE(out.find(option), std::string::npos) << command << ": " << out;
  }
  // A flag's value word: --no-lighting=false is lighting on; a bad word is a usage error.
  EXPECT_EQ(tool("render --sample --no-lighting=maybe").first, 2);
}

}  // namespace
