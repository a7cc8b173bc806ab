#include "keypoints/find_correspondences.h"

#include <algorithm>
#include <array>
#include <cctype>

#include <spdlog/spdlog.h>

#include "core/error.h"

namespace a3d::keypoints {
namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

bool contains_any(const std::string& s, std::initializer_list<const char*> words) {
  for (const char* w : words)
    if (s.find(w) != std::string::npos) return true;
  return false;
}

// Four-legged animals SuperAnimal-Quadruped was trained on (or close to), by common name.
constexpr std::array<const char*, 34> kQuadrupedWords = {
    "quadruped", "dog",    "puppy", "shiba", "wolf",  "fox",    "cat",     "kitten", "tiger",
    "lion",      "leopard", "horse", "pony",  "donkey", "zebra", "cow",    "bull",   "ox",
    "deer",      "elk",    "moose", "goat",  "sheep", "lamb",   "alpaca", "llama",  "camel",
    "giraffe",   "pig",    "boar",  "bear",  "rhino", "hippo",  "antelope"};

bool is_quadruped_word(const std::string& text) {
  const std::string t = lower(text);
  for (const char* w : kQuadrupedWords)
    if (t.find(w) != std::string::npos) return true;
  return false;
}

// Counts the distinct leg chains a rig names: front/back (or fore/hind) × left/right.
int named_legs(const asset::Skeleton& skeleton) {
  bool seen[2][2] = {};
  for (const auto& joint : skeleton.joints) {
    const std::string n = lower(joint.name);
    if (!contains_any(n, {"leg", "thigh", "paw", "hoof", "foot", "knee", "shin", "arm", "shoulder", "hip"})) continue;
    const int front = contains_any(n, {"front", "fore", "arm", "shoulder"}) ? 0
                      : contains_any(n, {"back", "hind", "rear", "hip", "thigh"}) ? 1
                                                                                  : -1;
    const bool left = contains_any(n, {"left", "_l", ".l", "l_"});
    const bool right = contains_any(n, {"right", "_r", ".r", "r_"});
    if (front < 0 || left == right) continue;
    seen[front][left ? 0 : 1] = true;
  }
  return int(seen[0][0]) + int(seen[0][1]) + int(seen[1][0]) + int(seen[1][1]);
}

}  // namespace

bool is_quadruped(const asset::Asset& asset, const std::string& category) {
  if (!category.empty()) return is_quadruped_word(category);
  if (is_quadruped_word(asset.name)) return true;
  return named_legs(asset.skeleton) == 4;
}

MethodChoice choose_method(const CorrespondenceRequest& request, const KeypointModels& models) {
  switch (request.method) {
    case Method::kSuperAnimal:
      if (!models.superanimal)
        fail(ErrorCode::kFailedPrecondition,
             "correspondence method 'superanimal' requested but no SuperAnimal model is loaded "
             "(the deployer exports it with tools/export_superanimal.py)");
      return {Method::kSuperAnimal, "requested explicitly"};
    case Method::kFeatures:
      if (!models.features)
        fail(ErrorCode::kFailedPrecondition, "correspondence method 'features' requested but no feature extractor is loaded");
      return {Method::kFeatures, "requested explicitly (" + models.features->describe() + ")"};
    case Method::kClassical: return {Method::kClassical, "requested explicitly"};
    case Method::kAuto: break;
  }
  const bool quadruped = request.asset_is_quadruped || (!request.category.empty() && is_quadruped_word(request.category));
  if (models.superanimal && quadruped) return {Method::kSuperAnimal, "auto: SuperAnimal model loaded and the asset is a quadruped"};
  std::string why = models.superanimal ? "the asset is not a quadruped" : "no SuperAnimal model";
  if (models.features && models.features->trained())
    return {Method::kFeatures, "auto: " + why + "; dense features (" + models.features->describe() + ")"};
  // Features of random weights (an init-weights model) would give noise matches: the classical
  // matcher does better, and the reason says so ("features" explicitly still runs them).
  const std::string no_features =
      models.features ? "the feature model has random weights (init-weights)" : "no feature extractor";
  const bool akaze = request.classical.detector == ClassicalOptions::Detector::kAkaze;
  return {Method::kClassical,
          "auto: " + why + " and " + no_features + "; classical " + (akaze ? "AKAZE" : "SIFT") + " matcher"};
}

SourceKeypoints source_keypoints(const std::vector<SourceView>& sources, const CorrespondenceRequest& request,
                                 const KeypointModels& models) {
  SourceKeypoints out;
  out.method = choose_method(request, models).method;
  if (out.method == Method::kFeatures) out.features = extract_source_features(*models.features, sources);
  if (out.method == Method::kSuperAnimal) out.superanimal = detect_source_keypoints(*models.superanimal, sources);
  return out;
}

CorrespondenceResult find_correspondences(const std::vector<SourceView>& sources, const std::vector<TargetView>& targets,
                                          const SourceGeometry& geometry, const CorrespondenceRequest& request,
                                          const KeypointModels& models) {
  validate_views(sources, targets);
  const MethodChoice choice = choose_method(request, models);
  CorrespondenceResult result;
  result.method = choice.method;
  result.reason = choice.reason;
  const SourceKeypoints* given = request.source.get();
  if (given && given->method != choice.method)
    invalid_argument("correspondences: the given source keypoints are for method {}, the request runs {}",
                     to_string(given->method), to_string(choice.method));
  switch (choice.method) {
    case Method::kSuperAnimal:
      result.views = match_superanimal(*models.superanimal, sources, targets, geometry, request.superanimal,
                                       given ? &given->superanimal : nullptr);
      break;
    case Method::kFeatures:
      result.views = match_features_with(*models.features, sources, targets, geometry, request.features,
                                         given ? &given->features : nullptr);
      break;
    default: result.views = match_classical(sources, targets, geometry, request.classical); break;
  }
  spdlog::info("keypoints: {} correspondences over {} views by {} ({})", result.total_pairs(), result.views.size(),
               to_string(result.method), result.reason);
  return result;
}

}  // namespace a3d::keypoints
