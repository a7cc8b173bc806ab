// Conversions shared by the stages built on the model rooms: request images → keypoint targets,
// correspondences → their API messages, a request's sampling fields → RSActrl options.
#pragma once

#include <string>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"
#include "diffusion/rsactrl.h"
#include "keypoints/correspondence.h"

namespace a3d::server {

// One keypoints::TargetView per image of `images` (masks optional: empty or one per image), each
// checked to be `size` × `size`; `field` names the repeated field in errors ("images").
std::vector<keypoints::TargetView> decode_targets(
    const google::protobuf::RepeatedPtrField<articulate3d::v1::Image>& images,
    const google::protobuf::RepeatedPtrField<articulate3d::v1::Image>* masks, int size,
    const std::string& field);

articulate3d::v1::ViewCorrespondences to_proto(const keypoints::ViewCorrespondences& view);
// The per-view event form: the matches plus their target-side keypoints.
articulate3d::v1::ViewKeypoints to_view_keypoints(const keypoints::ViewCorrespondences& view);

// RSActrl options of a Generate or Articulate (text mode) request: `steps` (0 = default) with its
// default depth, `guidance_scale` (0 = default) for both the articulation and the inversion. The
// tool resolves its --steps/--guidance the same way (tools/rsactrl_args.h; a test holds them equal).
diffusion::RsactrlOptions rsactrl_options(int steps, double guidance_scale);

}  // namespace a3d::server
