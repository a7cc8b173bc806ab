#include "rsactrl_args.h"

namespace a3d::tools {

const std::set<std::string>& rsactrl_option_names() {
  static const std::set<std::string> kNames = {"steps",        "depth",         "depth-mode",
                                               "guidance",     "inversion-guidance",
                                               "inversion-mode", "anchor-weight"};
  return kNames;
}

diffusion::RsactrlOptions rsactrl_options(const Args& args) {
  diffusion::RsactrlOptions o;
  o.set_steps(args.get_int("steps", o.steps));
  if (args.has("depth")) o.depth = args.get_int("depth", o.depth);
  o.set_guidance(args.get_double("guidance", o.guidance));
  o.inversion_guidance = args.get_double("inversion-guidance", o.inversion_guidance);
  o.inversion_mode = diffusion::parse_inversion_mode(args.get("inversion-mode", "authors"));
  o.depth_mode = diffusion::parse_depth_mode(args.get("depth-mode", "fixed"));
  o.anchor_weight = args.get_double("anchor-weight", o.anchor_weight);
  return o;
}

}  // namespace a3d::tools
