#include "solve/correspondences_io.h"

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace a3d::solve {
namespace {

using nlohmann::json;

double number(const json& j, const char* key, double fallback, const std::string& where) {
  if (!j.contains(key)) return fallback;
  if (!j[key].is_number()) invalid_argument("{}.{} must be a number", where, key);
  return j[key].get<double>();
}

double required_number(const json& j, const char* key, const std::string& where) {
  if (!j.contains(key)) invalid_argument("{}.{} is missing", where, key);
  return number(j, key, 0, where);
}

render::Camera parse_camera(const json& j, const std::string& where) {
  if (!j.is_object()) invalid_argument("{} must be an object", where);
  const double fov = number(j, "fov_y_deg", render::kReferenceFovYDeg, where);
  const int width = static_cast<int>(number(j, "width", 256, where));
  const int height = static_cast<int>(number(j, "height", 256, where));
  if (j.contains("world_to_camera")) {
    const json& m = j["world_to_camera"];
    if (!m.is_array() || m.size() != 16)
      invalid_argument("{}.world_to_camera must be an array of 16 numbers (row-major)", where);
    render::Camera cam;
    for (int i = 0; i < 16; ++i) {
      if (!m[i].is_number()) invalid_argument("{}.world_to_camera[{}] must be a number", where, i);
      cam.world_to_camera(i / 4, i % 4) = m[i].get<float>();
    }
    cam.fov_y_deg = static_cast<float>(fov);
    cam.width = width;
    cam.height = height;
    cam.near_plane = static_cast<float>(number(j, "near", 0.1, where));
    cam.far_plane = static_cast<float>(number(j, "far", 1000, where));
    return cam;
  }
  render::OrbitSpec spec;
  spec.azimuths_deg = {static_cast<float>(required_number(j, "azimuth_deg", where))};
  spec.elevation_deg = static_cast<float>(number(j, "elevation_deg", 0, where));
  spec.distance = static_cast<float>(number(j, "distance", 2.5, where));
  spec.fov_y_deg = static_cast<float>(fov);
  spec.width = width;
  spec.height = height;
  return render::orbit_cameras(spec).front();
}

}  // namespace

CorrespondenceFile parse_correspondences(const std::string& text) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {
    invalid_argument("correspondences: not valid JSON: {}", e.what());
  }
  if (!doc.is_object()) invalid_argument("correspondences: the document must be a JSON object");
  CorrespondenceFile file;
  if (doc.contains("framing")) {
    const json& f = doc["framing"];
    render::Framing framing;
    framing.scale = static_cast<float>(required_number(f, "scale", "framing"));
    if (f.contains("offset")) {
      if (!f["offset"].is_array() || f["offset"].size() != 3)
        invalid_argument("framing.offset must be an array of 3 numbers");
      for (int i = 0; i < 3; ++i) {
        if (!f["offset"][i].is_number()) invalid_argument("framing.offset[{}] must be a number", i);
        framing.offset[i] = f["offset"][i].get<float>();
      }
    }
    file.framing = framing;
  }
  if (!doc.contains("views") || !doc["views"].is_array())
    invalid_argument("correspondences: \"views\" must be an array");
  for (size_t v = 0; v < doc["views"].size(); ++v) {
    const json& jv = doc["views"][v];
    const std::string where = fmt::format("views[{}]", v);
    if (!jv.is_object() || !jv.contains("camera")) invalid_argument("{}.camera is missing", where);
    ViewObservations view{parse_camera(jv["camera"], where + ".camera"), {}};
    if (jv.contains("correspondences")) {
      const json& cs = jv["correspondences"];
      if (!cs.is_array()) invalid_argument("{}.correspondences must be an array", where);
      for (size_t i = 0; i < cs.size(); ++i) {
        const std::string w = fmt::format("{}.correspondences[{}]", where, i);
        const json& c = cs[i];
        if (!c.is_object()) invalid_argument("{} must be an object", w);
        Correspondence corr;
        const double tri = required_number(c, "triangle", w);
        if (tri < 0 || tri != std::floor(tri) || tri > 4294967295.0)
          invalid_argument("{}.triangle {} must be a non-negative integer", w, tri);
        corr.point.triangle = static_cast<uint32_t>(tri);
        corr.point.b1 = static_cast<float>(required_number(c, "b1", w));
        corr.point.b2 = static_cast<float>(required_number(c, "b2", w));
        if (!c.contains("target") || !c["target"].is_array() || c["target"].size() != 2 ||
            !c["target"][0].is_number() || !c["target"][1].is_number())
          invalid_argument("{}.target must be [u, v]", w);
        corr.target = {c["target"][0].get<float>(), c["target"][1].get<float>()};
        corr.confidence = static_cast<float>(number(c, "confidence", 1.0, w));
        view.correspondences.push_back(corr);
      }
    }
    file.views.push_back(std::move(view));
  }
  return file;
}

std::string correspondences_to_json(const CorrespondenceFile& file) {
  json doc;
  if (file.framing) {
    doc["framing"] = {{"scale", file.framing->scale},
                      {"offset", {file.framing->offset.x(), file.framing->offset.y(), file.framing->offset.z()}}};
  }
  doc["views"] = json::array();
  for (const ViewObservations& v : file.views) {
    json m = json::array();
    for (int i = 0; i < 16; ++i) m.push_back(v.camera.world_to_camera(i / 4, i % 4));
    json jv = {{"camera",
                {{"world_to_camera", m},
                 {"fov_y_deg", v.camera.fov_y_deg},
                 {"width", v.camera.width},
                 {"height", v.camera.height},
                 {"near", v.camera.near_plane},
                 {"far", v.camera.far_plane}}},
               {"correspondences", json::array()}};
    for (const Correspondence& c : v.correspondences)
      jv["correspondences"].push_back({{"triangle", c.point.triangle},
                                       {"b1", c.point.b1},
                                       {"b2", c.point.b2},
                                       {"target", {c.target.x(), c.target.y()}},
                                       {"confidence", c.confidence}});
    doc["views"].push_back(std::move(jv));
  }
  return doc.dump(1);
}

std::string result_to_json(const asset::Asset& asset, const SolveResult& r) {
  auto stats = [](const ResidualStats& s) {
    return json{{"count", s.count},   {"mean_px", s.mean_px}, {"median_px", s.median_px},
                {"rms_px", s.rms_px}, {"p90_px", s.p90_px},   {"max_px", s.max_px}};
  };
  json joints = json::array();
  std::vector<bool> is_free(asset.skeleton.joints.size(), false);
  for (int j : r.free_joints) is_free[j] = true;
  for (size_t j = 0; j < r.joint_rotations.size(); ++j) {
    const auto& q = r.joint_rotations[j];
    joints.push_back({{"name", asset.skeleton.joints[j].name},
                      {"free", static_cast<bool>(is_free[j])},
                      {"rotation_xyzw", {q.x(), q.y(), q.z(), q.w()}}});
  }
  json roots = json::array();
  for (size_t k = 0; k < r.root_joints.size() && k < r.root_translations.size(); ++k) {
    const auto& t = r.root_translations[k];
    roots.push_back({{"joint", asset.skeleton.joints.at(r.root_joints[k]).name}, {"translation", {t.x(), t.y(), t.z()}}});
  }
  json views = json::array();
  for (const auto& q : r.view_root_rotations) views.push_back({q.x(), q.y(), q.z(), q.w()});
  json doc = {{"joints", joints},
              {"view_root_rotations_xyzw", views},
              {"root_translations", roots},
              {"before", stats(r.before)},
              {"after", stats(r.after)},
              {"iterations", r.iterations},
              {"time_s", r.time_s},
              {"initial_cost", r.initial_cost},
              {"final_cost", r.final_cost},
              {"termination", r.termination},
              {"converged", r.converged}};
  return doc.dump(1);
}

}  // namespace a3d::solve
