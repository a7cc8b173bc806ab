// RSActrl command: posed target views from V source views (a folder of renders, or a mesh or the
// embedded sample rendered with the reference orbit) and a source/target prompt pair, with a progress bar.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "args.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "commands.h"
#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/rsactrl.h"
#include "diffusion/torch_threads.h"
#include "render/camera.h"
#include "render/renderer.h"
#include "progress_bar.h"
#include "rsactrl_args.h"

namespace a3d::tools {
namespace {

namespace fs = std::filesystem;
using namespace a3d::diffusion;

// Uniform grey, as the released targets (docs/rsactrl.md, "Background and outputs").
constexpr float kBackground = 0.5f;

// RGB(A) 8-bit → [3, size, size] in [−1, 1]; alpha is composited on the grey background.
at::Tensor to_tensor(const cv::Mat& image, int size, const std::string& where) {
  if (image.empty()) invalid_argument("{}: not a readable image", where);
  cv::Mat rgba;
  if (image.channels() == 4) rgba = image;
  else if (image.channels() == 3) cv::cvtColor(image, rgba, cv::COLOR_RGB2RGBA);
  else if (image.channels() == 1) cv::cvtColor(image, rgba, cv::COLOR_GRAY2RGBA);
  else invalid_argument("{}: {} channels", where, image.channels());
  if (rgba.depth() != CV_8U) invalid_argument("{}: only 8-bit images are supported", where);
  if (rgba.cols != size || rgba.rows != size) {
    cv::Mat resized;
    cv::resize(rgba, resized, {size, size}, 0, 0, rgba.cols > size ? cv::INTER_AREA : cv::INTER_CUBIC);
    rgba = resized;
  }
  cv::Mat f;
  rgba.convertTo(f, CV_32FC4, 1.0 / 255.0);
  at::Tensor t = at::from_blob(f.data, {size, size, 4}, at::kFloat).clone();
  const at::Tensor alpha = t.narrow(2, 3, 1);
  const at::Tensor rgb = t.narrow(2, 0, 3) * alpha + kBackground * (1 - alpha);
  return (rgb * 2 - 1).permute({2, 0, 1}).contiguous();
}

// Files are RGB(A) PNG/JPEG in view order when sorted by name (docs/rsactrl.md, "Background and
// outputs").
std::vector<at::Tensor> read_views(const std::string& dir, int size) {
  if (!fs::is_directory(dir)) not_found("--views: {} is not a directory", dir);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string ext = e.path().extension().string();
    if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg")) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) invalid_argument("--views: no .png/.jpg images in {}", dir);
  std::vector<at::Tensor> views;
  for (const fs::path& p : files) {
    cv::Mat bgr = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
    if (bgr.channels() == 3) cv::cvtColor(bgr, bgr, cv::COLOR_BGR2RGB);
    else if (bgr.channels() == 4) cv::cvtColor(bgr, bgr, cv::COLOR_BGRA2RGBA);
    views.push_back(to_tensor(bgr, size, p.string()));
  }
  return views;
}

// docs/rsactrl.md ("View count"): the multi-view model was trained on 4-view groups; the authors
// run 4, 8 or 12.
void check_view_count(int views, const std::string& where) {
  if (views != 4 && views != 8 && views != 12)
    invalid_argument("{}: {} views; RSActrl takes 4, 8 or 12", where, views);
}

std::vector<at::Tensor> render_views(const asset::Asset& a, const std::vector<render::Camera>& cams,
                                     const std::string& name) {
  auto renderer = render::Renderer::create({});
  render::RenderOptions options;
  options.background = {kBackground, kBackground, kBackground, 1.0f};
  options.buffers = render::kColor;
  const asset::Pose rest = asset::rest_pose(a.tree);
  const render::Framing framing = render::rest_framing(a);
  std::vector<at::Tensor> views;
  for (const render::ViewImages& v : renderer->render(a, rest, framing, cams, options))
    views.push_back(to_tensor(v.color, cams.front().width, name));
  return views;
}

void write_images(const at::Tensor& images, const std::string& dir, const std::vector<std::string>& names) {
  fs::create_directories(dir);
  const at::Tensor u8 = to_uint8_nhwc(images).contiguous();
  for (int64_t v = 0; v < u8.size(0); ++v) {
    const at::Tensor img = u8[v].contiguous();
    cv::Mat rgb(static_cast<int>(img.size(0)), static_cast<int>(img.size(1)), CV_8UC3, img.data_ptr<uint8_t>());
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    const std::string path = fmt::format("{}/{}.png", dir, names[v]);
    if (!cv::imwrite(path, bgr)) fail(ErrorCode::kInternal, "cannot write {}", path);
  }
}

// "a-b" (inclusive) → half-open [a, b + 1).
std::pair<int, int> parse_range(const std::string& text, const char* option) {
  const auto dash = text.find('-');
  try {
    if (dash == std::string::npos) {
      const int v = std::stoi(text);
      return {v, v + 1};
    }
    return {std::stoi(text.substr(0, dash)), std::stoi(text.substr(dash + 1)) + 1};
  } catch (const std::exception&) {
    invalid_argument("--{}: '{}' is not N or A-B", option, text);
  }
}

}  // namespace

int cmd_generate(const std::vector<std::string>& argv) {
  Args args(argv, {"sample", "no-time-shift", "no-rewire", "straightforward", "quiet"});
  args.allow_only({"model", "views", "mesh", "sample", "source-prompt", "prompt", "negative-prompt", "suffix", "out",
                   "num-views", "steps", "guidance", "inversion-guidance", "inversion-mode", "depth",
                   "depth-mode", "anchor-weight", "no-time-shift", "rewire-layers", "rewire-steps",
                   "no-rewire", "straightforward", "preview-every", "threads", "quiet"});
  const std::string out = args.require("out");
  if (args.has("views") + args.has("mesh") + args.has("sample") != 1)
    invalid_argument("give exactly one of --views DIR, --mesh FILE and --sample");
  const std::string source_prompt = args.require("source-prompt"), prompt = args.require("prompt");
  for (const auto& [option, text] : {std::pair{"source-prompt", &source_prompt}, {"prompt", &prompt}})
    if (text->find_first_not_of(" \t\r\n") == std::string::npos) invalid_argument("--{} is empty", option);
  if (!args.has("views")) check_view_count(args.get_int("num-views", 8), "--num-views");
  ThreadSettings threads;
  threads.intra_op = args.get_int("threads", 0);
  if (threads.intra_op < 0) invalid_argument("--threads must be >= 0");
  apply_torch_threads(threads);

  const MvDreamModel model = MvDreamModel::load(args.require("model"));
  const int size = static_cast<int>(model.config().unet.image_size * model.vae().downsample_factor());

  std::vector<at::Tensor> views;
  std::vector<render::Camera> cams;
  if (args.has("views")) {
    views = read_views(args.get("views", ""), size);
    check_view_count(static_cast<int>(views.size()), "--views " + args.get("views", ""));
    cams = render::reference_views(static_cast<int>(views.size()), size);
  } else {
    cams = render::reference_views(args.get_int("num-views", 8), size);
    const std::string mesh = args.get("mesh", "");
    views = args.has("sample") ? render_views(asset::make_sample_asset(), cams, "the embedded sample")
                               : render_views(asset::load_asset_file(mesh), cams, mesh);
  }
  std::vector<at::Tensor> cam_rows;
  for (const render::Camera& c : cams)
    cam_rows.push_back(at::tensor(std::vector<float>(c.conditioning.begin(), c.conditioning.end())));

  RsactrlOptions options = rsactrl_options(args);
  options.time_shift = !args.has("no-time-shift");
  options.rewire.enabled = !args.has("no-rewire");
  if (args.has("rewire-layers"))
    std::tie(options.rewire.layer_begin, options.rewire.layer_end) = parse_range(args.get("rewire-layers", ""), "rewire-layers");
  if (args.has("rewire-steps"))
    std::tie(options.rewire.step_begin, options.rewire.step_end) = parse_range(args.get("rewire-steps", ""), "rewire-steps");
  options.rewire_form = args.has("straightforward") ? RewireForm::kStraightforward : RewireForm::kEfficient;
  options.preview_every = args.get_int("preview-every", 0);

  const std::string suffix = args.get("suffix", ", 3d asset");
  const at::Tensor contexts = model.encode_prompts(
      {source_prompt + suffix, prompt + suffix, args.get("negative-prompt", "")});
  RsactrlInputs inputs;
  inputs.images = at::stack(views);
  inputs.cameras = at::stack(cam_rows);
  inputs.source_context = contexts.narrow(0, 0, 1);
  inputs.target_context = contexts.narrow(0, 1, 1);
  inputs.negative_context = contexts.narrow(0, 2, 1);

  std::vector<std::string> names;
  for (size_t v = 0; v < cams.size(); ++v) names.push_back(fmt::format("{}", v));
  RsactrlCallbacks callbacks;
  ProgressBar bar;
  if (!args.has("quiet"))
    callbacks.progress = [&](const ProgressEvent& e) { bar.update(e.phase, e.step, e.total, e.elapsed_s, e.eta_s); };
  callbacks.preview = [&](const Preview& p) { write_images(p.images, fmt::format("{}/previews/step{:03d}", out, p.step), names); };

  const RsactrlModel rsactrl = rsactrl_model(model);
  const RsactrlResult result = generate(rsactrl, inputs, options, callbacks);
  write_images(result.targets, out + "/targets", names);
  write_images(result.sources, out + "/sources", names);
  write_images(inputs.images, out + "/inputs", names);

  const RsactrlDiagnostics& d = result.diagnostics;
  nlohmann::json j;
  j["views"] = cams.size();
  j["depth"] = d.depth;
  j["depth_mode"] = to_string(d.depth_mode);
  j["inversion_mode"] = to_string(options.inversion_mode);
  j["inversion_noise_difference"] = d.inversion_noise_difference;
  j["inversion_noise_difference_rms"] = d.inversion_noise_difference_rms;
  j["articulation_noise_difference"] = d.articulation_noise_difference;
  for (const DepthScore& s : d.search_scores)
    j["search_scores"].push_back({{"depth", s.depth}, {"score", s.score}, {"mean", s.mean}, {"std", s.std},
                                  {"final", s.final}, {"stable", s.stable}});
  j["unet_calls"] = d.unet_calls;
  j["unet_images"] = d.unet_images;
  j["seconds"] = {{"encode", d.encode_s}, {"inversion", d.inversion_s}, {"search", d.search_s},
                  {"articulation", d.articulation_s}, {"decode", d.decode_s}, {"rewired_attention", d.attention_s}};
  std::ofstream(out + "/diagnostics.json") << j.dump(2) << "\n";
  fmt::print("generated {} posed views at depth {} ({} UNet calls) in {:.1f} s; wrote {}\n", cams.size(), d.depth,
             d.unet_calls, d.encode_s + d.inversion_s + d.search_s + d.articulation_s + d.decode_s, out);
  return 0;
}

}  // namespace a3d::tools
