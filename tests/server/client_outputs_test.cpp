// What `articulate3d … --out DIR` writes: every GLB, every image as PNG (in RGB order), the joint
// rotations as JSON, the contact sheet and the previews — checked on a synthetic result.
#include <algorithm>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "outputs.h"
#include "support/test_support.h"

namespace a3d::client {
namespace {

namespace pb = articulate3d::v1;

pb::Image rgb(int w, int h, unsigned char r, unsigned char g, unsigned char b) {
  pb::Image image;
  image.set_width(w);
  image.set_height(h);
  image.set_channels(3);
  image.set_format(pb::Image::FORMAT_U8);
  std::string data;
  for (int i = 0; i < w * h; ++i) data += {static_cast<char>(r), static_cast<char>(g), static_cast<char>(b)};
  image.set_data(data);
  return image;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

pb::ArticulateResult posed(const std::string& glb, const std::string& prompt) {
  pb::ArticulateResult a;
  a.set_posed_glb(glb);
  a.set_prompt(prompt);
  pb::JointRotation* r = a.add_rotations();
  r->set_joint("spine");
  for (float q : {0.0f, 0.0f, 0.6f, 0.8f}) r->add_rotation(q);
  *a.add_target_views() = rgb(4, 2, 200, 10, 30);
  *a.add_target_views() = rgb(4, 2, 1, 2, 3);
  *a.mutable_contact_sheet() = rgb(12, 2, 9, 8, 7);
  (*a.mutable_metrics())["pairs"] = 42;
  a.set_keypoint_method("classical");
  return a;
}

TEST(ClientOutputs, ArticulateWritesEveryGlbImageAndTheRotations) {
  pb::JobResult result;
  pb::ArticulateResult& a = *result.mutable_articulate() = posed("GLB-first", "a fox sitting");
  a.set_animated_glb("GLB-animated");
  *a.add_more() = posed("GLB-second", "a fox lying down");
  std::vector<pb::Progress> previews(1);
  previews[0].set_stage("rsactrl");
  previews[0].set_step(5);
  *previews[0].mutable_preview() = rgb(2, 2, 50, 60, 70);

  const std::string dir = test::temp_dir("a3d-cli-out");
  const std::vector<std::string> files = save_outputs(result, previews, dir);
  for (const char* f : {"result.pb", "posed.glb", "animated.glb", "rotations.json", "contact_sheet.png",
                        "target_00.png", "target_01.png", "summary.json", "prompt_01/posed.glb",
                        "prompt_01/rotations.json", "prompt_01/contact_sheet.png", "prompt_01/target_01.png",
                        "previews/rsactrl_step_005.png"}) {
    EXPECT_TRUE(std::filesystem::is_regular_file(dir + "/" + f)) << f;
    EXPECT_NE(std::find(files.begin(), files.end(), f), files.end()) << f;
  }
  EXPECT_EQ(slurp(dir + "/posed.glb"), "GLB-first");
  EXPECT_EQ(slurp(dir + "/animated.glb"), "GLB-animated");
  EXPECT_EQ(slurp(dir + "/prompt_01/posed.glb"), "GLB-second");
  for (const auto& entry : std::filesystem::recursive_directory_iterator(dir))
    EXPECT_NE(entry.path().extension(), ".ppm") << entry.path();

  const auto rotations = nlohmann::json::parse(slurp(dir + "/rotations.json"));
  ASSERT_TRUE(rotations.contains("spine"));
  EXPECT_FLOAT_EQ(rotations["spine"][3].get<float>(), 0.8f);
  EXPECT_EQ(nlohmann::json::parse(slurp(dir + "/prompt_01/summary.json"))["prompt"], "a fox lying down");

  // PNGs decode to the pixels sent, in RGB order (OpenCV reads BGR).
  const cv::Mat target = cv::imread(dir + "/target_00.png", cv::IMREAD_COLOR);
  ASSERT_EQ(target.cols, 4);
  ASSERT_EQ(target.rows, 2);
  EXPECT_EQ(target.at<cv::Vec3b>(1, 3), cv::Vec3b(30, 10, 200));
}

TEST(ClientOutputs, AGlbPathGetsThePosedGlbAndFloatBuffersStayInTheResult) {
  pb::JobResult result;
  *result.mutable_articulate() = posed("GLB-only", "");
  const std::string dir = test::temp_dir("a3d-cli-glb");
  EXPECT_EQ(save_outputs(result, {}, dir + "/fox.glb"), std::vector<std::string>{"fox.glb"});
  EXPECT_EQ(slurp(dir + "/fox.glb"), "GLB-only");
  pb::Image depth;
  depth.set_format(pb::Image::FORMAT_F32);
  depth.set_width(2);
  depth.set_height(2);
  depth.set_channels(1);
  depth.set_data(std::string(16, '\0'));
  EXPECT_TRUE(png_bytes(depth).empty());
  EXPECT_TRUE(png_bytes(rgb(3, 3, 1, 1, 1)).rfind("\x89PNG", 0) == 0);
}

}  // namespace
}  // namespace a3d::client
