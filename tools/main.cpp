// articulate3d-tool: offline entry points to every stage (inspect, render, solve, run-module, ...).
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "args.h"
#include "commands.h"
#include "core/error.h"

namespace {

using a3d::tools::Command;

const Command kCommands[] = {
    {"init-weights", "write a seeded random MVDream model directory of any config (--config tiny|full|PATH)", a3d::tools::cmd_init_weights},
    {"run-module", "run one diffusion module (unet, vae-encode, ..., ddim-invert) on a safetensors file", a3d::tools::cmd_run_module},
    {"generate", "RSActrl: posed target views from source views (--views DIR | --mesh F | --sample) and prompts", a3d::tools::cmd_generate},
    {"render", "render an asset's views: colour, depth, mask, triangle ids, barycentrics + contact sheet", a3d::tools::cmd_render},
    {"solve", "fit the skeleton to per-view correspondences (Ceres) and write the posed GLB", a3d::tools::cmd_solve},
    {"make-correspondences", "synthetic solve input: project surface points of a clip frame into the reference views", a3d::tools::cmd_make_correspondences},
    {"articulate", "the whole job: pose an asset to match target images or one of its own clip frames", a3d::tools::cmd_articulate},
    {"make-sample", "write the embedded rigged quadruped sample as GLB", a3d::tools::cmd_make_sample},
    {"inspect", "print skeleton, counts, bounds, clips and warnings of a glTF/GLB", a3d::tools::cmd_inspect},
};

void usage() {
  std::fprintf(stderr, "usage: articulate3d-tool COMMAND [options]\n\ncommands:\n");
  for (const Command& c : kCommands) std::fprintf(stderr, "  %-14s %s\n", c.name, c.summary);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    usage();
    return argc < 2 ? 2 : 0;
  }
  const std::string name = argv[1];
  std::vector<std::string> args(argv + 2, argv + argc);
  for (const Command& c : kCommands) {
    if (name != c.name) continue;
    try {
      return c.run(args);
    } catch (const a3d::tools::HelpRequested& help) {
      std::fputs(a3d::tools::help_text(std::string("articulate3d-tool ") + c.name + " [options]", c.summary, help).c_str(),
                 stdout);
      return 0;
    } catch (const a3d::Error& e) {
      std::fprintf(stderr, "articulate3d-tool %s: %s\n", c.name, e.what());
      return e.code() == a3d::ErrorCode::kInvalidArgument ? 2 : 1;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "articulate3d-tool %s: internal error: %s\n", c.name, e.what());
      return 1;
    }
  }
  std::fprintf(stderr, "articulate3d-tool: unknown command '%s'\n", name.c_str());
  usage();
  return 2;
}
