// The RSActrl options every tool command that samples (generate, articulate --prompt) reads from
// its command line, resolved as the server resolves a request's fields (server/stage_convert.h):
// --steps with its default depth unless --depth is given, --guidance for the articulation and the
// inversion unless --inversion-guidance is given.
#pragma once

#include <set>
#include <string>

#include "args.h"
#include "diffusion/rsactrl.h"

namespace a3d::tools {

// The option names rsactrl_options reads, for Args::allow_only.
const std::set<std::string>& rsactrl_option_names();

diffusion::RsactrlOptions rsactrl_options(const Args& args);

}  // namespace a3d::tools
