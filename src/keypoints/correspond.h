// The keypoint stage's entry point: choose a method for the request, run it, lift the render-side
// points onto the mesh and return the per-view correspondences of correspondence.h.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "keypoints/classical.h"
#include "keypoints/correspondence.h"
#include "keypoints/features.h"
#include "keypoints/superanimal.h"

namespace a3d::keypoints {

// The networks a server has loaded; every member may be null (then that method is unavailable).
struct KeypointModels {
  std::shared_ptr<const SuperAnimalDetector> superanimal;
  std::shared_ptr<const FeatureExtractor> features;
};

struct CorrespondenceRequest {
  Method method = Method::kAuto;
  // What the asset is, if the caller knows ("fox", "horse", "quadruped", "bird"); used by `auto`
  // together with the asset's skeleton to decide whether SuperAnimal applies.
  std::string category;
  bool asset_is_quadruped = false;  // set by the caller from is_quadruped() or its own knowledge
  ClassicalOptions classical;
  SuperAnimalPairingOptions superanimal;
  FeatureMatchOptions features;
  // The source renders' feature maps from models.features (one per view), when the caller already
  // has them: the pipeline extracts them once per asset and reuses them for every target. Null:
  // extracted here.
  std::shared_ptr<const std::vector<FeatureMap>> source_features;
};

struct MethodChoice {
  Method method = Method::kClassical;
  std::string reason;
};

// `auto`: SuperAnimal when its model is loaded and the asset is a quadruped, else diffusion
// features when the extractor is loaded, else the classical matcher. An explicit method whose
// model is not loaded is an error (kFailedPrecondition), not a silent fallback.
MethodChoice choose_method(const CorrespondenceRequest& request, const KeypointModels& models);

// Heuristic from the rig and the name: a skeleton with four leg chains (joint names mentioning
// leg/thigh/paw/hoof/foot on front/back or left/right sides) or a known four-legged category.
bool is_quadruped(const asset::Asset& asset, const std::string& category = {});

CorrespondenceResult find_correspondences(const std::vector<SourceView>& sources,
                                          const std::vector<TargetView>& targets,
                                          const SourceGeometry& geometry,
                                          const CorrespondenceRequest& request,
                                          const KeypointModels& models);

}  // namespace a3d::keypoints
