// Render-room command: render an asset from the reference orbit and write every buffer as PNG.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "args.h"
#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "commands.h"
#include "core/error.h"
#include "pipeline/evaluation.h"
#include "pipeline/tail.h"
#include "render/renderer.h"
#include "render/visualize.h"

namespace a3d::tools {
namespace {

// "clip@seconds" or "clip" (its first key) → pose; "" → rest pose.
asset::Pose parse_pose(const asset::Asset& a, const std::string& spec) {
  if (spec.empty() || spec == "rest") return asset::rest_pose(a.tree);
  const ClipAt c = parse_clip_at("pose", spec, false);
  const asset::AnimationClip* clip = asset::find_clip(a, c.clip);  // clip_pose names the clips if null
  return pipeline::clip_pose(a, c.clip, c.seconds.value_or(clip ? clip->start : 0.0f));
}

void write_png(const std::string& path, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  if (!cv::imwrite(path, bgr)) fail(ErrorCode::kInternal, "cannot write {}", path);
}

}  // namespace

int cmd_render(const std::vector<std::string>& argv) {
  Args args(argv, {"no-lighting"});
  args.allow_only({"mesh", "pose", "views", "size", "out", "device", "no-lighting", "elevation", "distance", "fov"});
  const std::string out = args.require("out");
  const asset::Asset a = asset::load_asset_file(args.require("mesh"));
  const asset::Pose pose = parse_pose(a, args.get("pose", ""));
  const int views = args.get_int("views", 8), size = args.get_int("size", 512);

  std::vector<render::Camera> cams;
  if (args.has("elevation") || args.has("distance") || args.has("fov")) {
    render::OrbitSpec spec;
    spec.elevation_deg = static_cast<float>(args.get_double("elevation", 0.0));
    spec.distance = static_cast<float>(args.get_double("distance", render::kReferenceDistance));
    spec.fov_y_deg = static_cast<float>(args.get_double("fov", render::kReferenceFovYDeg));
    spec.width = spec.height = size;
    for (int v = 0; v < views; ++v) spec.azimuths_deg.push_back(360.0f * v / std::max(views, 1));
    cams = render::orbit_cameras(spec);
  } else {
    cams = render::reference_views(views, size);
  }

  render::RendererConfig config;
  config.device = args.get("device", "");
  auto renderer = render::Renderer::create(config);
  render::RenderOptions options;
  options.lighting = !args.has("no-lighting");
  const render::Framing framing = render::rest_framing(a);
  const auto t0 = std::chrono::steady_clock::now();
  const auto images = renderer->render(a, pose, framing, cams, options);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();

  std::filesystem::create_directories(out);
  for (size_t v = 0; v < images.size(); ++v)
    for (auto& [name, img] : render::visualize_view(images[v]))
      write_png(fmt::format("{}/view{}_{}.png", out, v, name), img);
  write_png(out + "/contact_sheet.png", render::contact_sheet(images));
  fmt::print("rendered {} views of {}x{} ({} triangles) on {} in {:.1f} ms; wrote {}\n", images.size(), size, size,
             a.mesh.triangle_count(), renderer->info().device_name, ms, out);
  return 0;
}

}  // namespace a3d::tools
