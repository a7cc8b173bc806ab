// Factories of the stages built on the model rooms: DetectKeypoints (src/keypoints), Generate
// (src/diffusion RSActrl) and Articulate (src/pipeline). Each is always registered and
// reports NOT_SERVING with the reason when the resident renderer or model it needs is missing.
#pragma once

#include <memory>

#include "server/stage.h"

namespace a3d::server {

std::unique_ptr<Stage> make_keypoints_stage(const StageEnvironment& environment);
std::unique_ptr<Stage> make_generate_stage(const StageEnvironment& environment);
std::unique_ptr<Stage> make_articulate_stage(const StageEnvironment& environment);

}  // namespace a3d::server
