// One request, one set of RSActrl options, whichever entry point it comes through: the server's
// reading of a Generate/Articulate request's steps and guidance_scale (server/stage_convert.h)
// and the tool's reading of --steps/--guidance (tools/rsactrl_args.h) must agree, because the
// depth decides how far the articulation departs from the source and a user compares the two.
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "diffusion/rsactrl.h"
#include "tools/rsactrl_args.h"
#include "server/stage_convert.h"

namespace a3d {
namespace {

TEST(RsactrlResolution, ServerAndToolResolveTheSameRequestAlike) {
  for (const int steps : {0, 1, 2, 3, 5, 7, 10, 15, 25, 35, 50, 100, 1000}) {
    for (const double guidance : {0.0, 1.0, 7.5}) {
      SCOPED_TRACE(::testing::Message() << "steps " << steps << ", guidance " << guidance);
      const diffusion::RsactrlOptions server = server::rsactrl_options(steps, guidance);
      // The tool has no "0 = default": a request with a default field is a command line without it.
      std::vector<std::string> argv;
      if (steps > 0) argv.insert(argv.end(), {"--steps", std::to_string(steps)});
      if (guidance > 0) argv.insert(argv.end(), {"--guidance", std::to_string(guidance)});
      const diffusion::RsactrlOptions tool = tools::rsactrl_options(tools::Args(argv));
      EXPECT_EQ(server.steps, tool.steps);
      EXPECT_EQ(server.depth, tool.depth);
      EXPECT_DOUBLE_EQ(server.guidance, tool.guidance);
      EXPECT_DOUBLE_EQ(server.inversion_guidance, tool.inversion_guidance);
      EXPECT_EQ(server.depth_mode, tool.depth_mode);
      EXPECT_EQ(server.inversion_mode, tool.inversion_mode);
      EXPECT_DOUBLE_EQ(server.anchor_weight, tool.anchor_weight);
      EXPECT_GE(server.depth, 1);
      EXPECT_LE(server.depth, server.steps);
    }
  }
}

TEST(RsactrlResolution, DepthIsSevenTenthsOfTheStepsAndAnExplicitDepthWins) {
  EXPECT_EQ(diffusion::RsactrlOptions().depth, 35);  // of the default 50 steps
  EXPECT_EQ(diffusion::default_depth(50), 35);
  EXPECT_EQ(diffusion::default_depth(10), 7);
  EXPECT_EQ(diffusion::default_depth(5), 4);  // 3.5 rounds up
  EXPECT_EQ(diffusion::default_depth(1), 1);
  EXPECT_EQ(diffusion::default_depth(2), 1);
  // Before one rule, the tool kept min(35, steps): 10 steps gave depth 10 against the server's 7.
  EXPECT_EQ(tools::rsactrl_options(tools::Args({"--steps", "10"})).depth, 7);
  EXPECT_EQ(tools::rsactrl_options(tools::Args({"--steps", "10", "--depth", "9"})).depth, 9);
  // --guidance sets both scales, as the server's guidance_scale does; the inversion can differ.
  const diffusion::RsactrlOptions split =
      tools::rsactrl_options(tools::Args({"--guidance", "5", "--inversion-guidance", "1"}));
  EXPECT_DOUBLE_EQ(split.guidance, 5.0);
  EXPECT_DOUBLE_EQ(split.inversion_guidance, 1.0);
}

}  // namespace
}  // namespace a3d
