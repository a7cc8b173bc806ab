// The network side of the feature path: the second of the two keypoint TUs that include libtorch.
#include "keypoints/features_torch.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>

#include <c10/core/InferenceMode.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>
#include <torch/script.h>

#include "core/error.h"
#include "diffusion/ddim.h"
#include "keypoints/masks.h"

namespace a3d::keypoints {
namespace {

// RGB(A)8 images → [N, 3, size, size] float in [0, 1].
at::Tensor images_to_tensor(const std::vector<cv::Mat>& images, int size) {
  at::Tensor out = at::empty({static_cast<int64_t>(images.size()), 3, size, size}, at::kFloat);
  for (size_t i = 0; i < images.size(); ++i) {
    cv::Mat rgb = to_rgb(images[i]);
    if (rgb.rows != size || rgb.cols != size) {
      const bool shrink = rgb.rows > size || rgb.cols > size;
      cv::resize(rgb, rgb, cv::Size(size, size), 0, 0, shrink ? cv::INTER_AREA : cv::INTER_CUBIC);
    }
    float* dst = out[static_cast<int64_t>(i)].data_ptr<float>();
    const size_t plane = static_cast<size_t>(size) * size;
    for (int y = 0; y < size; ++y) {
      const cv::Vec3b* row = rgb.ptr<cv::Vec3b>(y);
      for (int x = 0; x < size; ++x)
        for (int c = 0; c < 3; ++c) dst[c * plane + static_cast<size_t>(y) * size + x] = row[x][c] / 255.0f;
    }
  }
  return out;
}

at::Tensor l2_normalise_channels(const at::Tensor& x) {  // [N, C, h, w]
  return x / x.norm(2, {1}, /*keepdim=*/true).clamp_min(1e-12);
}

// [N, C, h, w] unit-norm features → one FeatureMap per image covering image_w × image_h pixels.
std::vector<FeatureMap> to_feature_maps(const at::Tensor& features, const std::vector<cv::Mat>& images) {
  const at::Tensor hwc = features.permute({0, 2, 3, 1}).contiguous().to(at::kFloat);
  std::vector<FeatureMap> maps;
  for (int64_t i = 0; i < hwc.size(0); ++i) {
    FeatureMap m;
    m.height = static_cast<int>(hwc.size(1));
    m.width = static_cast<int>(hwc.size(2));
    m.channels = static_cast<int>(hwc.size(3));
    m.image_width = images[i].cols;
    m.image_height = images[i].rows;
    const float* p = hwc[i].data_ptr<float>();
    m.data.assign(p, p + static_cast<size_t>(m.height) * m.width * m.channels);
    maps.push_back(std::move(m));
  }
  return maps;
}

void check_images(const std::vector<cv::Mat>& images, const std::vector<render::Camera>& cameras, const char* who) {
  if (images.empty()) invalid_argument("{}: no images", who);
  if (images.size() != cameras.size()) invalid_argument("{}: {} images but {} cameras", who, images.size(), cameras.size());
  for (size_t i = 0; i < images.size(); ++i)
    if (images[i].empty() || (images[i].type() != CV_8UC3 && images[i].type() != CV_8UC4))
      invalid_argument("{}: image {} must be RGB or RGBA 8-bit", who, i);
}

}  // namespace

DiffusionFeatureExtractor::DiffusionFeatureExtractor(const diffusion::MultiViewUNet& unet,
                                                     const diffusion::AutoencoderKL& vae,
                                                     const diffusion::ScheduleConfig& schedule, at::Tensor context,
                                                     DiffusionFeatureOptions options)
    : unet_(unet), vae_(vae), scale_factor_(schedule.scale_factor), context_(std::move(context)), options_(std::move(options)) {
  const auto& cfg = unet_.config();
  if (!vae_.has_encoder()) invalid_argument("diffusion features: the VAE was loaded without its encoder");
  if (context_.dim() != 3 || context_.size(0) != 1 || context_.size(2) != cfg.context_dim)
    invalid_argument("diffusion features: context must be [1, T, {}], got {}", cfg.context_dim,
                     fmt::format("{}", fmt::join(context_.sizes().vec(), "x")));
  if (options_.output_blocks.empty()) invalid_argument("diffusion features: no decoder blocks to tap");
  for (int block : options_.output_blocks)
    if (block < 0 || block >= unet_.num_output_blocks())
      invalid_argument("diffusion features: output block {} outside the UNet's {} decoder blocks", block,
                       unet_.num_output_blocks());
  if (options_.timestep < 0 || options_.timestep >= schedule.timesteps)
    invalid_argument("diffusion features: timestep {} outside 0..{}", options_.timestep, schedule.timesteps - 1);
  const int64_t multiple = vae_.downsample_factor() * (int64_t{1} << (cfg.channel_mult.size() - 1));
  if (options_.input_size <= 0 || options_.input_size % multiple != 0)
    invalid_argument("diffusion features: input size {} must be a positive multiple of {}", options_.input_size, multiple);
  if (options_.grid <= 0 || options_.grid > 512) invalid_argument("diffusion features: grid {} outside 1..512", options_.grid);
  alphas_cumprod_ = diffusion::NoiseSchedule::make(schedule).alphas_cumprod_f64;
}

std::string DiffusionFeatureExtractor::describe() const {
  return fmt::format("MVDream UNet output_blocks [{}], t={}, {} px, grid {}", fmt::join(options_.output_blocks, ","),
                     options_.timestep, options_.input_size, options_.grid);
}

std::vector<FeatureMap> DiffusionFeatureExtractor::extract(const std::vector<cv::Mat>& images,
                                                          const std::vector<render::Camera>& cameras) const {
  check_images(images, cameras, "diffusion features");
  const int64_t n = static_cast<int64_t>(images.size());
  const int64_t frames = options_.num_frames > 0 ? options_.num_frames : n;
  if (n % frames != 0) invalid_argument("diffusion features: {} images do not split into groups of {} views", n, frames);
  const auto& cfg = unet_.config();

  c10::InferenceMode inference;
  const at::Tensor pixels = images_to_tensor(images, options_.input_size) * 2.0 - 1.0;
  const at::Tensor z0 = vae_.encode(pixels).mean * scale_factor_;
  // One fixed noise tensor shared by every image (sd-dino), so render and target see the same noise.
  at::Generator gen = at::detail::createCPUGenerator(options_.noise_seed);
  const at::Tensor eps = at::randn({1, z0.size(1), z0.size(2), z0.size(3)}, gen, at::kFloat);
  const double abar = alphas_cumprod_[options_.timestep].item<double>();
  const at::Tensor xt = std::sqrt(abar) * z0 + std::sqrt(1.0 - abar) * eps;
  const at::Tensor t = at::full({n}, options_.timestep, at::kLong);
  const at::Tensor context = context_.to(at::kFloat).expand({n, context_.size(1), context_.size(2)}).contiguous();
  std::optional<at::Tensor> camera;
  if (cfg.camera_dim > 0) {
    at::Tensor c = at::empty({n, 16}, at::kFloat);
    for (int64_t i = 0; i < n; ++i)
      for (int k = 0; k < 16; ++k) c[i][k] = cameras[i].conditioning[k];
    if (cfg.camera_dim != 16) invalid_argument("diffusion features: UNet camera_dim {} is not 16", cfg.camera_dim);
    camera = c;
  }

  // The pass stops after the last tapped block: the rest of the decoder is not computed.
  const std::vector<at::Tensor> maps = unet_.decoder_features(xt, t, context, camera, frames, options_.output_blocks);
  if (maps.size() != options_.output_blocks.size())
    internal_error("diffusion features: got {} of {} decoder maps", maps.size(), options_.output_blocks.size());
  const double weight = 1.0 / std::sqrt(static_cast<double>(maps.size()));
  std::vector<at::Tensor> parts;
  for (const at::Tensor& map : maps) {
    at::Tensor f = l2_normalise_channels(map.to(at::kFloat));
    f = at::upsample_bilinear2d(f, {options_.grid, options_.grid}, /*align_corners=*/false);
    parts.push_back(l2_normalise_channels(f) * weight);
  }
  return to_feature_maps(at::cat(parts, 1), images);
}

struct DinoFeatureExtractor::Impl {
  std::string path;
  int input_size = 840, grid = 60;
  mutable torch::jit::script::Module module;
  mutable std::mutex mutex;
};

DinoFeatureExtractor::DinoFeatureExtractor(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DinoFeatureExtractor::~DinoFeatureExtractor() = default;

std::shared_ptr<DinoFeatureExtractor> DinoFeatureExtractor::load(const std::string& path, int input_size, int grid) {
  namespace fs = std::filesystem;
  if (!fs::exists(path)) not_found("DINOv2 model '{}' does not exist", path);
  if (input_size <= 0 || input_size % 14 != 0) invalid_argument("DINOv2: input size {} must be a positive multiple of 14", input_size);
  if (grid <= 0 || grid > 512) invalid_argument("DINOv2: grid {} outside 1..512", grid);
  auto impl = std::make_unique<Impl>();
  impl->path = path;
  impl->input_size = input_size;
  impl->grid = grid;
  try {
    impl->module = torch::jit::load(path, torch::kCPU);
  } catch (const c10::Error& e) {
    invalid_argument("DINOv2 model '{}' is not a loadable TorchScript module: {}", path, e.what_without_backtrace());
  }
  impl->module.eval();
  spdlog::info("keypoints: DINOv2 '{}' loaded ({} px, grid {})", fs::path(path).filename().string(), input_size, grid);
  return std::shared_ptr<DinoFeatureExtractor>(new DinoFeatureExtractor(std::move(impl)));
}

std::string DinoFeatureExtractor::describe() const {
  return fmt::format("DINOv2 TorchScript at {} px, grid {}", impl_->input_size, impl_->grid);
}

std::vector<FeatureMap> DinoFeatureExtractor::extract(const std::vector<cv::Mat>& images,
                                                     const std::vector<render::Camera>& cameras) const {
  check_images(images, cameras, "DINOv2 features");
  c10::InferenceMode inference;
  at::Tensor x = images_to_tensor(images, impl_->input_size);
  const at::Tensor mean = at::tensor({0.485f, 0.456f, 0.406f}).view({1, 3, 1, 1});
  const at::Tensor stdv = at::tensor({0.229f, 0.224f, 0.225f}).view({1, 3, 1, 1});
  x = (x - mean) / stdv;
  at::Tensor tokens;
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    try {
      const auto result = impl_->module.forward({x});
      if (!result.isTensor()) invalid_argument("DINOv2 model '{}' must return one tensor", impl_->path);
      tokens = result.toTensor();
    } catch (const c10::Error& e) {
      invalid_argument("DINOv2 model '{}' failed on [{}, 3, {}, {}]: {}", impl_->path, images.size(), impl_->input_size,
                       impl_->input_size, e.what_without_backtrace());
    }
  }
  const int64_t side = impl_->input_size / 14;
  if (tokens.dim() != 3 || tokens.size(0) != x.size(0) || tokens.size(1) != side * side)
    invalid_argument("DINOv2 model '{}' returned {}, expected [{}, {}, C] (block-11 tokens without CLS)", impl_->path,
                     fmt::format("{}", fmt::join(tokens.sizes().vec(), "x")), x.size(0), side * side);
  at::Tensor f = tokens.to(at::kFloat).permute({0, 2, 1}).reshape({x.size(0), tokens.size(2), side, side});
  f = l2_normalise_channels(f);
  if (impl_->grid != side) f = l2_normalise_channels(at::upsample_bilinear2d(f, {impl_->grid, impl_->grid}, false));
  return to_feature_maps(f, images);
}

FusedFeatureExtractor::FusedFeatureExtractor(std::shared_ptr<const FeatureExtractor> first,
                                             std::shared_ptr<const FeatureExtractor> second)
    : first_(std::move(first)), second_(std::move(second)) {
  if (!first_ || !second_) invalid_argument("fused features: both extractors are required");
}

std::string FusedFeatureExtractor::describe() const { return first_->describe() + " + " + second_->describe(); }

std::vector<FeatureMap> FusedFeatureExtractor::extract(const std::vector<cv::Mat>& images,
                                                      const std::vector<render::Camera>& cameras) const {
  const auto a = first_->extract(images, cameras);
  const auto b = second_->extract(images, cameras);
  if (a.size() != b.size()) internal_error("fused features: {} vs {} maps", a.size(), b.size());
  std::vector<FeatureMap> out;
  for (size_t i = 0; i < a.size(); ++i) {
    const FeatureMap bb = (b[i].height == a[i].height && b[i].width == a[i].width) ? b[i] : resample_features(b[i], a[i].height, a[i].width);
    out.push_back(fuse_features(a[i], bb));
  }
  return out;
}

FeatureMap resample_features(const FeatureMap& map, int height, int width) {
  map.validate("resample features");
  if (height <= 0 || width <= 0) invalid_argument("resample features: target grid {}x{} is empty", height, width);
  c10::InferenceMode inference;
  const at::Tensor src = at::from_blob(const_cast<float*>(map.data.data()), {1, map.height, map.width, map.channels}, at::kFloat)
                             .permute({0, 3, 1, 2});
  const at::Tensor dst = l2_normalise_channels(at::upsample_bilinear2d(src, {height, width}, false));
  const at::Tensor hwc = dst.permute({0, 2, 3, 1}).contiguous();
  FeatureMap out;
  out.height = height, out.width = width, out.channels = map.channels;
  out.image_width = map.image_width, out.image_height = map.image_height;
  out.data.assign(hwc.data_ptr<float>(), hwc.data_ptr<float>() + hwc.numel());
  return out;
}

}  // namespace a3d::keypoints
