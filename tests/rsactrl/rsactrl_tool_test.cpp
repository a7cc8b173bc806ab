// articulate3d-tool generate as a user runs it: a real process on the tiny random model, the
// embedded sample rendered with the reference orbit, files out, and bad input refused with a message
// that names the problem.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/test_support.h"

namespace a3d {
namespace {

namespace fs = std::filesystem;

struct ToolRun {
  int code = -1;
  std::string output;  // stdout and stderr together
};

ToolRun run_tool(const std::string& args) {
  const std::string log = test::temp_dir("rsactrl_tool") + "/log.txt";
  const std::string cmd = std::string(A3D_TOOL_PATH) + " " + args + " > " + log + " 2>&1";
  const int status = std::system(cmd.c_str());
  std::ifstream in(log);
  std::stringstream text;
  text << in.rdbuf();
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, text.str()};
}

std::string common_args(int steps = 3, int depth = 2) {
  return "--model " + test::shared_path("goldens/tiny") + " --source-prompt 'a dog' --prompt 'a dog sitting' --steps " +
         std::to_string(steps) + " --depth " + std::to_string(depth) + " --threads 2";
}

std::string image_path(const std::string& out, const std::string& dir, int view) {
  return out + "/" + dir + "/" + std::to_string(view) + ".png";
}

TEST(RsactrlTool, GeneratesFromTheSampleThenFromItsOwnInputViews) {
  const std::string out = test::temp_dir("rsactrl_tool") + "/sample";
  const ToolRun run = run_tool("generate " + common_args() + " --sample --num-views 4 --out " + out);
  ASSERT_EQ(run.code, 0) << run.output;
  // The progress bar ends each phase at step/total and names the phase.
  EXPECT_NE(run.output.find("inversion"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("articulation"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("3/3"), std::string::npos) << run.output;
  for (const char* dir : {"targets", "sources", "inputs"})
    for (int v = 0; v < 4; ++v)
      EXPECT_TRUE(fs::is_regular_file(image_path(out, dir, v))) << dir << " " << v;
  std::ifstream diag_file(out + "/diagnostics.json");
  const nlohmann::json diag = nlohmann::json::parse(diag_file);
  EXPECT_EQ(diag.at("views"), 4);
  EXPECT_EQ(diag.at("depth"), 2);
  // 3 inversion steps (the whole trajectory is kept for anchoring) + 3 articulation steps (the
  // time-shifted schedule from depth 2 runs the full length).
  EXPECT_EQ(diag.at("unet_calls"), 6);

  // The rendered inputs, read back as a --views folder, go through the same path.
  const std::string again = test::temp_dir("rsactrl_tool") + "/views";
  const ToolRun from_views =
      run_tool("generate " + common_args() + " --quiet --views " + out + "/inputs --out " + again);
  ASSERT_EQ(from_views.code, 0) << from_views.output;
  EXPECT_EQ(from_views.output.find("ETA"), std::string::npos) << "--quiet printed the bar";
  EXPECT_TRUE(fs::is_regular_file(again + "/targets/3.png"));
}

TEST(RsactrlTool, BadInputIsRefusedWithAMessage) {
  const std::string out = test::temp_dir("rsactrl_tool") + "/bad";
  struct Case {
    std::string args, message;
    int code;
  };
  const std::string model = "--model " + test::shared_path("goldens/tiny");
  const Case cases[] = {
      {"--model " + out + "/no-such-model --source-prompt a --prompt b --sample", "no-such-model", 1},
      {model + " --source-prompt a --prompt '  ' --sample", "--prompt is empty", 2},
      {model + " --source-prompt '' --prompt b --sample", "--source-prompt is empty", 2},
      {model + " --source-prompt a --sample", "prompt", 2},
      {model + " --source-prompt a --prompt b --sample --num-views 5", "5 views; RSActrl takes 4, 8 or 12", 2},
      {model + " --source-prompt a --prompt b --sample --mesh x.glb", "exactly one of", 2},
      {model + " --source-prompt a --prompt b --views " + out + "/none", "not a directory", 1},
      {model + " --source-prompt a --prompt b --sample --steps 0", "steps 0", 2},
      {model + " --source-prompt a --prompt b --mesh " + out + "/missing.glb", "missing.glb", 1},
  };
  for (const Case& c : cases) {
    const ToolRun run = run_tool("generate " + c.args + " --out " + out);
    EXPECT_EQ(run.code, c.code) << c.args << "\n" << run.output;
    EXPECT_NE(run.output.find(c.message), std::string::npos) << c.args << "\n" << run.output;
  }
  // A --views folder whose image count is not 4, 8 or 12: three copies of one view.
  const std::string three = out + "/three";
  fs::create_directories(three);
  const std::string sample = test::temp_dir("rsactrl_tool") + "/one";
  ASSERT_EQ(run_tool("generate " + common_args(1, 1) + " --quiet --sample --num-views 4 --out " +
                     sample).code,
            0);
  for (int i = 0; i < 3; ++i)
    fs::copy_file(sample + "/inputs/0.png", three + "/" + std::to_string(i) + ".png",
                  fs::copy_options::overwrite_existing);
  const ToolRun run = run_tool("generate " + model + " --source-prompt a --prompt b --views " + three + " --out " + out);
  EXPECT_EQ(run.code, 2) << run.output;
  EXPECT_NE(run.output.find("3 views; RSActrl takes 4, 8 or 12"), std::string::npos) << run.output;
}

}  // namespace
}  // namespace a3d
