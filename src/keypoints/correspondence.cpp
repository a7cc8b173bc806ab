#include "keypoints/correspondence.h"

#include "asset/pose.h"
#include "core/error.h"

namespace a3d::keypoints {
namespace {

void check_colour(const cv::Mat& m, const char* what, size_t v) {
  if (m.empty()) invalid_argument("view {}: {} is empty", v, what);
  if (m.type() != CV_8UC3 && m.type() != CV_8UC4)
    invalid_argument("view {}: {} must be 8-bit RGB or RGBA, got OpenCV type {}", v, what, m.type());
}

void check_plane(const cv::Mat& m, int type, const char* what, const char* type_name, size_t v,
                 const cv::Size& size) {
  if (m.empty()) invalid_argument("view {}: {} is missing", v, what);
  if (m.type() != type) invalid_argument("view {}: {} must be {}, got OpenCV type {}", v, what, type_name, m.type());
  if (m.size() != size)
    invalid_argument("view {}: {} is {}x{} but the render is {}x{}", v, what, m.cols, m.rows, size.width,
                     size.height);
}

}  // namespace

SourceView source_view(const render::ViewImages& render, const render::Camera& camera) {
  return {render.color, render.mask, render.triangle, render.barycentric, camera};
}

std::vector<SourceView> source_views(const std::vector<render::ViewImages>& renders,
                                     const std::vector<render::Camera>& cameras) {
  if (renders.size() != cameras.size())
    invalid_argument("source views: {} renders but {} cameras", renders.size(), cameras.size());
  std::vector<SourceView> out;
  for (size_t v = 0; v < renders.size(); ++v) out.push_back(source_view(renders[v], cameras[v]));
  return out;
}

SourceGeometry source_geometry(const asset::Asset& asset, const asset::Pose& pose, const render::Framing& framing) {
  SourceGeometry g;
  for (const Eigen::Vector3f& p : asset::posed_vertices(asset, pose)) g.vertices.push_back(framing.apply(p));
  g.indices = asset.mesh.indices;
  const asset::SkinnedMesh& mesh = asset.mesh;
  if (mesh.uv0.size() != mesh.positions.size()) return g;
  std::vector<int> texture(mesh.triangle_count(), -1);
  bool any = false;
  for (const auto& sub : mesh.submeshes) {
    if (sub.material < 0 || sub.material >= static_cast<int>(asset.materials.size())) continue;
    const asset::Material& m = asset.materials[sub.material];
    if (m.base_color_texture < 0 || m.base_color_uv_set != 0) continue;
    for (uint32_t i = sub.first_index; i + 2 < sub.first_index + sub.index_count && i / 3 < texture.size(); i += 3) {
      texture[i / 3] = m.base_color_texture;
      any = true;
    }
  }
  if (any) {
    g.texcoords = mesh.uv0;
    g.triangle_texture = std::move(texture);
  }
  return g;
}

std::string_view to_string(Method method) {
  switch (method) {
    case Method::kAuto: return "auto";
    case Method::kSuperAnimal: return "superanimal";
    case Method::kFeatures: return "features";
    case Method::kClassical: return "classical";
  }
  return "unknown";
}

Method parse_method(std::string_view name) {
  for (Method m : {Method::kAuto, Method::kSuperAnimal, Method::kFeatures, Method::kClassical})
    if (name == to_string(m)) return m;
  invalid_argument("unknown correspondence method '{}' (expected auto, superanimal, features or classical)",
                   name);
}

size_t CorrespondenceResult::total_pairs() const {
  size_t n = 0;
  for (const auto& v : views) n += v.pairs.size();
  return n;
}

void validate_views(const std::vector<SourceView>& sources, const std::vector<TargetView>& targets) {
  if (sources.empty()) invalid_argument("correspondences: no source views");
  if (sources.size() != targets.size())
    invalid_argument("correspondences: {} source views but {} target views", sources.size(), targets.size());
  for (size_t v = 0; v < sources.size(); ++v) {
    const SourceView& s = sources[v];
    check_colour(s.colour, "source render", v);
    const cv::Size size = s.colour.size();
    check_plane(s.mask, CV_8UC1, "source mask", "CV_8UC1", v, size);
    check_plane(s.triangle_ids, CV_32SC1, "triangle-id buffer", "CV_32SC1", v, size);
    check_plane(s.barycentrics, CV_32FC2, "barycentric buffer", "CV_32FC2", v, size);
    if (s.camera.width != size.width || s.camera.height != size.height)
      invalid_argument("view {}: camera is {}x{} but the render is {}x{}", v, s.camera.width,
                       s.camera.height, size.width, size.height);
    if (cv::countNonZero(s.mask) == 0) invalid_argument("view {}: source mask is empty (nothing rendered)", v);
    if (cv::countNonZero(s.triangle_ids >= 0) == 0)
      invalid_argument("view {}: triangle-id buffer has no foreground pixel", v);

    const TargetView& t = targets[v];
    check_colour(t.image, "target image", v);
    if (t.image.size() != size)
      invalid_argument("view {}: target image is {}x{} but the source render is {}x{}", v, t.image.cols,
                       t.image.rows, size.width, size.height);
    if (!t.mask.empty()) {
      check_plane(t.mask, CV_8UC1, "target mask", "CV_8UC1", v, size);
      if (cv::countNonZero(t.mask) == 0) invalid_argument("view {}: target mask is empty", v);
    }
  }
}

}  // namespace a3d::keypoints
