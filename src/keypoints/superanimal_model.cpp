// The SuperAnimal network behind SuperAnimalDetector: one of the two keypoint TUs that include
// libtorch. Everything around it (crop, normalisation, decoding) is in superanimal.cpp.
#include <filesystem>
#include <fstream>
#include <mutex>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/script.h>

#include "core/error.h"
#include "keypoints/masks.h"
#include "keypoints/superanimal.h"

namespace a3d::keypoints {
namespace fs = std::filesystem;

namespace {

constexpr const char* kDefaultFile = "superanimal_quadruped.pt";

// The file a path names: itself, or inside a model directory the default name or what model.json's
// "keypoints"."superanimal_quadruped" says.
fs::path resolve_model_file(const fs::path& path) {
  if (!fs::exists(path)) not_found("SuperAnimal model '{}' does not exist", path.string());
  if (!fs::is_directory(path)) return path;
  const fs::path manifest = path / "model.json";
  if (fs::exists(manifest)) {
    std::ifstream in(manifest);
    nlohmann::json j = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded()) invalid_argument("model directory '{}': model.json is not valid JSON", path.string());
    if (j.contains("keypoints") && j["keypoints"].contains("superanimal_quadruped")) {
      const fs::path named = path / j["keypoints"]["superanimal_quadruped"].get<std::string>();
      if (!fs::exists(named))
        not_found("model directory '{}': model.json names SuperAnimal file '{}', which does not exist",
                  path.string(), named.filename().string());
      return named;
    }
  }
  const fs::path fallback = path / kDefaultFile;
  if (!fs::exists(fallback))
    not_found("model directory '{}' has no {} (the deployer exports it with tools/export_superanimal.py)",
              path.string(), kDefaultFile);
  return fallback;
}

SuperAnimalManifest read_manifest(const fs::path& model_file) {
  SuperAnimalManifest m;
  fs::path json = model_file;
  json.replace_extension(".json");
  if (!fs::exists(json)) return m;
  std::ifstream in(json);
  const nlohmann::json j = nlohmann::json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object()) invalid_argument("SuperAnimal manifest '{}' is not a JSON object", json.string());
  try {
    m.architecture = j.value("architecture", m.architecture);
    m.input_size = j.value("input_size", m.input_size);
    m.stride = j.value("stride", m.stride);
    m.locref_std = j.value("locref_std", m.locref_std);
    if (j.contains("mean")) m.mean = j["mean"].get<std::array<float, 3>>();
    if (j.contains("std")) m.std = j["std"].get<std::array<float, 3>>();
    m.source_sha256 = j.value("source_sha256", std::string());
    if (j.contains("keypoints")) {
      const auto names = j["keypoints"].get<std::vector<std::string>>();
      if (names.size() != kSuperAnimalKeypoints)
        invalid_argument("SuperAnimal manifest '{}' lists {} keypoints, expected 39", json.string(), names.size());
      for (int k = 0; k < kSuperAnimalKeypoints; ++k)
        if (names[k] != superanimal_keypoint_names()[k])
          invalid_argument("SuperAnimal manifest '{}': keypoint {} is '{}', expected '{}'", json.string(), k, names[k],
                           superanimal_keypoint_names()[k]);
    }
  } catch (const nlohmann::json::exception& e) {
    invalid_argument("SuperAnimal manifest '{}': {}", json.string(), e.what());
  }
  if (m.input_size <= 0 || m.input_size > 2048 || m.stride <= 0)
    invalid_argument("SuperAnimal manifest '{}': input size {} / stride {} invalid", json.string(), m.input_size, m.stride);
  return m;
}

}  // namespace

struct SuperAnimalDetector::Impl {
  std::string path;
  SuperAnimalManifest manifest;
  mutable torch::jit::script::Module module;
  mutable std::mutex mutex;  // a TorchScript module's forward is not documented as re-entrant
};

SuperAnimalDetector::SuperAnimalDetector(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SuperAnimalDetector::~SuperAnimalDetector() = default;
const SuperAnimalManifest& SuperAnimalDetector::manifest() const { return impl_->manifest; }
const std::string& SuperAnimalDetector::path() const { return impl_->path; }

std::shared_ptr<SuperAnimalDetector> SuperAnimalDetector::load(const std::string& path) {
  const fs::path file = resolve_model_file(path);
  auto impl = std::make_unique<Impl>();
  impl->path = file.string();
  impl->manifest = read_manifest(file);
  try {
    impl->module = torch::jit::load(file.string(), torch::kCPU);
  } catch (const c10::Error& e) {
    invalid_argument("SuperAnimal model '{}' is not a loadable TorchScript module: {}", file.string(),
                     e.what_without_backtrace());
  }
  impl->module.eval();
  std::shared_ptr<SuperAnimalDetector> detector(new SuperAnimalDetector(std::move(impl)));
  // Probe the contract once at load so a wrong file fails here, not in the middle of a request.
  const int n = detector->manifest().input_size;
  const NetworkOutput probe = detector->run_crops({cv::Mat::zeros(n, n, CV_8UC3)});
  spdlog::info("keypoints: SuperAnimal '{}' loaded ({}, heatmap {}x{}, stride {}{})", file.filename().string(),
               detector->manifest().architecture, probe.layout.height, probe.layout.width, probe.layout.stride,
               probe.locref.empty() ? "" : ", locref");
  return detector;
}

SuperAnimalDetector::NetworkOutput SuperAnimalDetector::run_crops(const std::vector<cv::Mat>& crops) const {
  const SuperAnimalManifest& m = impl_->manifest;
  if (crops.empty()) invalid_argument("SuperAnimal: no crops to run");
  const int n = m.input_size;
  torch::Tensor input = torch::empty({static_cast<int64_t>(crops.size()), 3, n, n}, torch::kFloat32);
  for (size_t i = 0; i < crops.size(); ++i) {
    if (crops[i].type() != CV_8UC3 || crops[i].rows != n || crops[i].cols != n)
      invalid_argument("SuperAnimal: crop {} must be RGB8 {}x{}", i, n, n);
    normalise_crop(crops[i], input[static_cast<int64_t>(i)].data_ptr<float>(), m.mean, m.std);
  }

  torch::jit::IValue result;
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    c10::InferenceMode guard;
    try {
      result = impl_->module.forward({input});
    } catch (const std::exception& e) {
      invalid_argument("SuperAnimal model '{}' failed on input [{}, 3, {}, {}]: {}", impl_->path, crops.size(), n, n,
                       e.what());
    }
  }
  torch::Tensor heat, locref;
  if (result.isTensor()) {
    heat = result.toTensor();
  } else if (result.isTuple() && !result.toTuple()->elements().empty()) {
    const auto& elems = result.toTuple()->elements();
    heat = elems[0].toTensor();
    if (elems.size() > 1) locref = elems[1].toTensor();
  } else {
    invalid_argument("SuperAnimal model '{}' must return a heatmap tensor or (heatmap, locref)", impl_->path);
  }
  const int64_t count = static_cast<int64_t>(crops.size());
  if (heat.dim() != 4 || heat.size(0) != count || heat.size(1) != kSuperAnimalKeypoints)
    invalid_argument("SuperAnimal model '{}' returned heatmaps of shape {}, expected [{}, 39, H, W]", impl_->path,
                     fmt::format("{}", fmt::join(heat.sizes().vec(), "x")), count);
  NetworkOutput out;
  out.layout.height = static_cast<int>(heat.size(2));
  out.layout.width = static_cast<int>(heat.size(3));
  out.layout.stride = m.stride;
  out.layout.locref_std = m.locref_std;
  heat = heat.to(torch::kFloat32).contiguous();
  out.heatmaps.assign(heat.data_ptr<float>(), heat.data_ptr<float>() + heat.numel());
  if (locref.defined()) {
    if (locref.dim() != 4 || locref.size(0) != count || locref.size(1) != 2 * kSuperAnimalKeypoints ||
        locref.size(2) != heat.size(2) || locref.size(3) != heat.size(3))
      invalid_argument("SuperAnimal model '{}' returned locref of shape {}, expected [{}, 78, {}, {}]", impl_->path,
                       fmt::format("{}", fmt::join(locref.sizes().vec(), "x")), count, heat.size(2), heat.size(3));
    locref = locref.to(torch::kFloat32).contiguous();
    out.locref.assign(locref.data_ptr<float>(), locref.data_ptr<float>() + locref.numel());
  }
  return out;
}

std::vector<KeypointSet> SuperAnimalDetector::detect(const std::vector<cv::Mat>& images,
                                                     const std::vector<cv::Mat>& masks, float pad_fraction) const {
  if (images.size() != masks.size())
    invalid_argument("SuperAnimal: {} images but {} masks", images.size(), masks.size());
  std::vector<CropBox> boxes;
  std::vector<cv::Mat> crops;
  for (size_t i = 0; i < images.size(); ++i) {
    if (masks[i].size() != images[i].size())
      invalid_argument("SuperAnimal: image {} is {}x{} but its mask {}x{}", i, images[i].cols, images[i].rows,
                       masks[i].cols, masks[i].rows);
    boxes.push_back(crop_box_for_mask(masks[i], pad_fraction, impl_->manifest.input_size));
    crops.push_back(crop_with_context(images[i], boxes.back()));
  }
  const NetworkOutput net = run_crops(crops);
  const size_t per_heat = static_cast<size_t>(kSuperAnimalKeypoints) * net.layout.height * net.layout.width;
  std::vector<KeypointSet> sets(images.size());
  for (size_t i = 0; i < images.size(); ++i) {
    const auto kps = decode_heatmaps(net.heatmaps.data() + i * per_heat, net.layout,
                                     net.locref.empty() ? nullptr : net.locref.data() + 2 * i * per_heat);
    sets[i].box = boxes[i];
    for (int k = 0; k < kSuperAnimalKeypoints; ++k)
      sets[i].keypoints[k] = {boxes[i].to_image(kps[k].px), kps[k].score};
  }
  return sets;
}

std::vector<KeypointSet> detect_source_keypoints(const SuperAnimalDetector& detector,
                                                 const std::vector<SourceView>& sources) {
  std::vector<cv::Mat> images, masks;
  for (const SourceView& s : sources) images.push_back(s.colour), masks.push_back(s.mask);
  return detector.detect(images, masks);
}

std::vector<ViewCorrespondences> match_superanimal(const SuperAnimalDetector& detector,
                                                   const std::vector<SourceView>& sources,
                                                   const std::vector<TargetView>& targets,
                                                   const SourceGeometry& geometry,
                                                   const SuperAnimalPairingOptions& options,
                                                   const std::vector<KeypointSet>* source_sets) {
  validate_views(sources, targets);
  if (source_sets && source_sets->size() != sources.size())
    invalid_argument("superanimal: {} source detections for {} source views", source_sets->size(), sources.size());
  std::vector<cv::Mat> images, masks;
  if (!source_sets)
    for (const SourceView& s : sources) images.push_back(s.colour), masks.push_back(s.mask);
  for (size_t v = 0; v < targets.size(); ++v) images.push_back(targets[v].image), masks.push_back(target_mask(targets[v], v));
  const std::vector<KeypointSet> all = detector.detect(images, masks);
  if (source_sets) return pair_superanimal(sources, targets, geometry, *source_sets, all, options);
  const std::vector<KeypointSet> src(all.begin(), all.begin() + sources.size());
  const std::vector<KeypointSet> tgt(all.begin() + sources.size(), all.end());
  return pair_superanimal(sources, targets, geometry, src, tgt, options);
}

}  // namespace a3d::keypoints
