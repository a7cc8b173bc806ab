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

// The per-asset half of a correspondence request: the renders' feature maps (method features) or
// SuperAnimal detections (method superanimal), one per source view, from `models`. The classical
// matcher keeps nothing here: its detection on the renders is part of its per-pair matching.
struct SourceKeypoints {
  Method method = Method::kClassical;
  std::vector<FeatureMap> features;
  std::vector<KeypointSet> superanimal;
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
  // What the source renders yield for the chosen method, when the caller already has it (the
  // pipeline computes it once per asset and reuses it for every target); null: computed here.
  std::shared_ptr<const SourceKeypoints> source;
};

struct MethodChoice {
  Method method = Method::kClassical;
  std::string reason;
};

// `auto`: SuperAnimal when its model is loaded and the asset is a quadruped, else diffusion
// features when the extractor is loaded, else the classical matcher. An explicit method whose
// model is not loaded is an error (kFailedPrecondition), not a silent fallback.
MethodChoice choose_method(const CorrespondenceRequest& request, const KeypointModels& models);

// Computes the source side of `request` for the method choose_method picks (nothing for classical).
SourceKeypoints source_keypoints(const std::vector<SourceView>& sources, const CorrespondenceRequest& request,
                                 const KeypointModels& models);

// Heuristic from the rig and the name: a skeleton with four leg chains (joint names mentioning
// leg/thigh/paw/hoof/foot on front/back or left/right sides) or a known four-legged category.
bool is_quadruped(const asset::Asset& asset, const std::string& category = {});

CorrespondenceResult find_correspondences(const std::vector<SourceView>& sources,
                                          const std::vector<TargetView>& targets,
                                          const SourceGeometry& geometry,
                                          const CorrespondenceRequest& request,
                                          const KeypointModels& models);

}  // namespace a3d::keypoints
