#include "outputs.h"

#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <google/protobuf/util/json_util.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace a3d::client {
namespace {

namespace pb = articulate3d::v1;

class Writer {
 public:
  explicit Writer(std::string root) : root_(std::move(root)) {}

  void bytes(const std::string& name, const std::string& data) {
    const std::string path = root_ + "/" + name;
    std::filesystem::create_directories(std::filesystem::path(path).parent_path());
    std::ofstream out(path, std::ios::binary);
    if (!out || !out.write(data.data(), static_cast<std::streamsize>(data.size())))
      fail(ErrorCode::kInternal, "cannot write '{}'", path);
    written_.push_back(name);
  }
  void png(const std::string& name, const pb::Image& image) {
    const std::string data = png_bytes(image);
    if (!data.empty()) bytes(name, data);
  }
  void json(const std::string& name, const nlohmann::json& j) { bytes(name, j.dump(2) + "\n"); }
  std::vector<std::string> written() const { return written_; }

 private:
  std::string root_;
  std::vector<std::string> written_;
};

nlohmann::json rotations_json(const google::protobuf::RepeatedPtrField<pb::JointRotation>& rotations) {
  // Joint name → local rotation quaternion [x, y, z, w] (glTF order), in the skin's joint order.
  nlohmann::json j = nlohmann::json::object();
  for (const pb::JointRotation& r : rotations) j[r.joint()] = std::vector<float>(r.rotation().begin(), r.rotation().end());
  return j;
}

nlohmann::json metrics_json(const google::protobuf::Map<std::string, double>& metrics) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [name, value] : metrics) j[name] = value;
  return j;
}

void save_articulate(const pb::ArticulateResult& a, const std::string& dir, Writer& w) {
  const std::string at = dir.empty() ? "" : dir + "/";
  if (!a.posed_glb().empty()) w.bytes(at + "posed.glb", a.posed_glb());
  if (!a.animated_glb().empty()) w.bytes(at + "animated.glb", a.animated_glb());
  w.json(at + "rotations.json", rotations_json(a.rotations()));
  if (a.has_contact_sheet()) w.png(at + "contact_sheet.png", a.contact_sheet());
  for (int i = 0; i < a.target_views_size(); ++i) w.png(at + fmt::format("target_{:02d}.png", i), a.target_views(i));
  nlohmann::json summary = {{"prompt", a.prompt()},
                            {"keypoint_method", a.keypoint_method()},
                            {"keypoint_reason", a.keypoint_reason()},
                            {"metrics", metrics_json(a.metrics())}};
  w.json(at + "summary.json", summary);
  for (int i = 0; i < a.more_size(); ++i) save_articulate(a.more(i), at + fmt::format("prompt_{:02d}", i + 1), w);
}

std::string proto_json(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.add_whitespace = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, options);
  return out;
}

}  // namespace

std::string png_bytes(const pb::Image& image) {
  if (image.format() == pb::Image::FORMAT_PNG) return image.data();
  const int w = image.width(), h = image.height(), ch = image.channels();
  if (image.format() != pb::Image::FORMAT_U8 || (ch != 1 && ch != 3 && ch != 4) || w <= 0 || h <= 0 ||
      image.data().size() != static_cast<size_t>(w) * h * ch)
    return {};
  const cv::Mat rgb(h, w, CV_8UC(ch), const_cast<char*>(image.data().data()));
  cv::Mat bgr;
  if (ch == 3) cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  else if (ch == 4) cv::cvtColor(rgb, bgr, cv::COLOR_RGBA2BGRA);
  else bgr = rgb;
  std::vector<uchar> png;
  if (!cv::imencode(".png", bgr, png)) fail(ErrorCode::kInternal, "cannot encode a {}x{} image as PNG", w, h);
  return std::string(png.begin(), png.end());
}

std::vector<std::string> save_outputs(const pb::JobResult& result, const std::vector<pb::Progress>& previews,
                                      const std::string& out) {
  if (out.empty()) return {};
  if (result.has_articulate() && out.size() > 4 && out.substr(out.size() - 4) == ".glb") {
    Writer w(std::filesystem::path(out).parent_path().string().empty() ? "." : std::filesystem::path(out).parent_path().string());
    w.bytes(std::filesystem::path(out).filename().string(), result.articulate().posed_glb());
    return w.written();
  }
  std::filesystem::create_directories(out);
  Writer w(out);
  w.bytes("result.pb", result.SerializeAsString());
  for (const pb::RenderedView& v : result.render().views()) {
    w.png(fmt::format("view_{:02d}_color.png", v.index()), v.color());
    w.png(fmt::format("view_{:02d}_mask.png", v.index()), v.mask());
  }
  if (result.has_generate()) {
    const pb::GenerateResult& g = result.generate();
    for (int i = 0; i < g.target_views_size(); ++i) w.png(fmt::format("target_{:02d}.png", i), g.target_views(i));
    for (int i = 0; i < g.source_views_size(); ++i) w.png(fmt::format("source_{:02d}.png", i), g.source_views(i));
    w.json("metrics.json", metrics_json(g.metrics()));
  }
  if (result.has_keypoints()) {
    // A SolvePoseRequest body: `articulate3d solve --request correspondences.json --asset …`.
    pb::SolvePoseRequest solve;
    *solve.mutable_correspondences() = result.keypoints().correspondences();
    w.bytes("correspondences.json", proto_json(solve) + "\n");
    w.json("summary.json", {{"method", result.keypoints().method()}, {"reason", result.keypoints().reason()}});
  }
  if (result.has_solve()) {
    w.json("rotations.json", rotations_json(result.solve().rotations()));
    w.json("summary.json", {{"iterations", result.solve().iterations()}, {"metrics", metrics_json(result.solve().metrics())}});
  }
  if (result.has_articulate()) save_articulate(result.articulate(), "", w);
  for (const pb::Progress& p : previews) {
    const std::string stage = p.phase().empty() ? p.stage() : p.stage() + "_" + p.phase();
    w.png(fmt::format("previews/{}_step_{:03d}.png", stage, p.step()), p.preview());
  }
  return w.written();
}

}  // namespace a3d::client
