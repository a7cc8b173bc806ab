// What `articulate3d … --out DIR` writes for a finished job: every output the result holds, as
// files a user opens directly — GLBs, PNG images, the joint rotations and metrics as JSON — and
// the whole result as result.pb for anything else (depth and id buffers, raw metrics).
//
//   render      view_VV_color.png, view_VV_mask.png
//   generate    target_VV.png, source_VV.png, metrics.json
//   keypoints   correspondences.json (a SolvePoseRequest body for `solve --request`), summary.json
//   solve       rotations.json, summary.json
//   articulate  posed.glb, rotations.json, contact_sheet.png, target_VV.png, summary.json;
//               with more prompts also animated.glb (one keyframe per prompt) and
//               prompt_NN/ (the same files) for every further prompt
//   previews    previews/STAGE_step_SSS.png, one per preview the job sent
#pragma once

#include <string>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"

namespace a3d::client {

// `out` ending in .glb (articulate only) receives just the posed GLB; otherwise it is a directory.
// Returns the files written, relative to `out`.
std::vector<std::string> save_outputs(const articulate3d::v1::JobResult& result,
                                      const std::vector<articulate3d::v1::Progress>& previews,
                                      const std::string& out);

// An 8-bit image (1, 3 or 4 channels, RGB order) or an already encoded PNG, as PNG bytes; empty
// for images that are not 8-bit colour or grey (depth, ids: those stay in result.pb).
std::string png_bytes(const articulate3d::v1::Image& image);

}  // namespace a3d::client
