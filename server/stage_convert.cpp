#include "server/stage_convert.h"

#include <algorithm>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "server/image_codec.h"

namespace a3d::server {

namespace pb = articulate3d::v1;

std::vector<keypoints::TargetView> decode_targets(
    const google::protobuf::RepeatedPtrField<pb::Image>& images,
    const google::protobuf::RepeatedPtrField<pb::Image>* masks, int size, const std::string& field) {
  if (masks && !masks->empty() && masks->size() != images.size())
    invalid_argument("{} masks given for {} {}; give none or one per image", masks->size(),
                     images.size(), field);
  std::vector<keypoints::TargetView> targets;
  for (int i = 0; i < images.size(); ++i) {
    keypoints::TargetView target;
    target.image = decode_u8_image(images[i], fmt::format("{}[{}]", field, i), size, size);
    if (target.image.channels() == 1) cv::cvtColor(target.image, target.image, cv::COLOR_GRAY2RGB);
    if (masks && !masks->empty()) {
      target.mask = decode_u8_image((*masks)[i], fmt::format("masks[{}]", i), size, size);
      if (target.mask.channels() != 1) invalid_argument("masks[{}] must have 1 channel", i);
    }
    targets.push_back(std::move(target));
  }
  return targets;
}

pb::ViewCorrespondences to_proto(const keypoints::ViewCorrespondences& view) {
  pb::ViewCorrespondences out;
  out.set_view(view.view);
  for (const keypoints::Correspondence& c : view.pairs) {
    pb::Correspondence* m = out.add_matches();
    m->mutable_point()->set_triangle(c.surface.triangle);
    m->mutable_point()->set_b1(c.surface.b1);
    m->mutable_point()->set_b2(c.surface.b2);
    m->set_u(c.target_px.x());
    m->set_v(c.target_px.y());
    m->set_weight(std::max(c.confidence, 1e-6f));  // 0 would read as "1" (the API default)
  }
  return out;
}

pb::ViewKeypoints to_view_keypoints(const keypoints::ViewCorrespondences& view) {
  pb::ViewKeypoints out;
  out.set_view(view.view);
  const pb::ViewCorrespondences matches = to_proto(view);
  *out.mutable_matches() = matches.matches();
  for (const keypoints::Correspondence& c : view.pairs) {
    pb::Keypoint* k = out.add_keypoints();
    k->set_u(c.target_px.x());
    k->set_v(c.target_px.y());
    k->set_score(c.confidence);
    k->set_label(c.name);
  }
  return out;
}

diffusion::RsactrlOptions rsactrl_options(int steps, double guidance_scale) {
  diffusion::RsactrlOptions o;
  if (steps > 0) o.set_steps(steps);
  if (guidance_scale > 0) o.set_guidance(guidance_scale);
  return o;
}

}  // namespace a3d::server
