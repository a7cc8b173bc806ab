// load → save → load keeps everything; a posed save, reloaded, reproduces the posed vertices.
#include <cstring>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/gltf_save.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::asset {
namespace {

void expect_same_content(const Asset& a, const Asset& b) {
  EXPECT_EQ(a.mesh.positions, b.mesh.positions);
  EXPECT_EQ(a.mesh.normals, b.mesh.normals);
  EXPECT_EQ(a.mesh.uv0, b.mesh.uv0);
  EXPECT_EQ(a.mesh.colors, b.mesh.colors);
  EXPECT_EQ(a.mesh.indices, b.mesh.indices);
  EXPECT_EQ(a.mesh.joints, b.mesh.joints);
  EXPECT_EQ(a.mesh.weights, b.mesh.weights);
  ASSERT_EQ(a.mesh.submeshes.size(), b.mesh.submeshes.size());
  for (size_t i = 0; i < a.mesh.submeshes.size(); ++i) {
    EXPECT_EQ(a.mesh.submeshes[i].material, b.mesh.submeshes[i].material);
    EXPECT_EQ(a.mesh.submeshes[i].index_count, b.mesh.submeshes[i].index_count);
  }
  ASSERT_EQ(a.skeleton.joints.size(), b.skeleton.joints.size());
  for (size_t j = 0; j < a.skeleton.joints.size(); ++j) {
    EXPECT_EQ(a.skeleton.joints[j].name, b.skeleton.joints[j].name);
    EXPECT_EQ(a.skeleton.joints[j].node, b.skeleton.joints[j].node);
    EXPECT_EQ(a.skeleton.joints[j].parent, b.skeleton.joints[j].parent);
    EXPECT_EQ(a.skeleton.joints[j].inverse_bind, b.skeleton.joints[j].inverse_bind);
  }
  ASSERT_EQ(a.materials.size(), b.materials.size());
  for (size_t i = 0; i < a.materials.size(); ++i) {
    EXPECT_EQ(a.materials[i].name, b.materials[i].name);
    EXPECT_EQ(a.materials[i].base_color_factor, b.materials[i].base_color_factor);
    EXPECT_EQ(a.materials[i].base_color_texture, b.materials[i].base_color_texture);
  }
  ASSERT_EQ(a.textures.size(), b.textures.size());
  for (size_t i = 0; i < a.textures.size(); ++i) {
    EXPECT_EQ(a.textures[i].width, b.textures[i].width);
    EXPECT_TRUE(a.textures[i].rgba == b.textures[i].rgba) << "texture " << i;
  }
}

void expect_same_clip(const AnimationClip& a, const AnimationClip& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.start, b.start);
  EXPECT_EQ(a.end, b.end);
  ASSERT_EQ(a.channels.size(), b.channels.size());
  for (size_t c = 0; c < a.channels.size(); ++c) {
    EXPECT_EQ(a.channels[c].node, b.channels[c].node);
    EXPECT_EQ(a.channels[c].path, b.channels[c].path);
    EXPECT_EQ(a.channels[c].interpolation, b.channels[c].interpolation);
    EXPECT_EQ(a.channels[c].times, b.channels[c].times);
    EXPECT_EQ(a.channels[c].values, b.channels[c].values);
  }
}

class RoundTrip : public ::testing::TestWithParam<const char*> {};

Asset load_param(const char* which) {
  if (std::string(which) == "sample") return make_sample_asset();
  return load_asset_file(test::shared_path(std::string("assets/") + which));
}

std::string stem(const char* which) {
  std::string n = which;
  for (char& c : n)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return n;
}

TEST_P(RoundTrip, SaveThenLoadKeepsEverything) {
  const Asset a = load_param(GetParam());
  const std::vector<uint8_t> saved = save_glb(a);
  test::keep_glb(saved, "saved_" + stem(GetParam()));
  const Asset b = load_asset_bytes(saved, "copy.glb");
  expect_same_content(a, b);
  ASSERT_EQ(a.clips.size(), b.clips.size());
  for (size_t i = 0; i < a.clips.size(); ++i) expect_same_clip(a.clips[i], b.clips[i]);
  ASSERT_EQ(a.tree.nodes.size(), b.tree.nodes.size());
  for (size_t n = 0; n < a.tree.nodes.size(); ++n) {
    EXPECT_EQ(a.tree.nodes[n].name, b.tree.nodes[n].name);
    EXPECT_EQ(a.tree.nodes[n].parent, b.tree.nodes[n].parent);
    EXPECT_TRUE(a.tree.nodes[n].rest.matrix().isApprox(b.tree.nodes[n].rest.matrix(), 1e-6f)) << n;
  }
}

TEST_P(RoundTrip, PosedSaveReproducesThePosedVertices) {
  const Asset a = load_param(GetParam());
  ASSERT_FALSE(a.clips.empty());
  const AnimationClip& source = a.clips.back();
  const Pose pose = sample_clip(a, source, source.start + 0.6f * source.duration());
  const auto expected = posed_vertices(a, pose);
  const float tol = 1e-5f * bounds(expected).diagonal();

  const std::vector<uint8_t> posed = save_posed_glb(a, pose);
  test::keep_glb(posed, "posed_" + stem(GetParam()));
  const Asset b = load_asset_bytes(posed, "posed.glb");
  expect_same_content(a, b);  // same mesh, skin, materials, textures
  // The nodes now hold the pose: the reloaded rest pose is the posed shape.
  const auto at_rest = posed_vertices(b, rest_pose(b.tree));
  ASSERT_EQ(at_rest.size(), expected.size());
  for (size_t v = 0; v < expected.size(); ++v) ASSERT_LE((at_rest[v] - expected[v]).norm(), tol) << v;
  // The added clip goes from the original rest (t = 0) to the pose (t = 1); old clips survive.
  ASSERT_EQ(b.clips.size(), a.clips.size() + 1);
  for (size_t i = 0; i < a.clips.size(); ++i) expect_same_clip(a.clips[i], b.clips[i]);
  const AnimationClip* added = find_clip(b, "articulate3d");
  ASSERT_NE(added, nullptr);
  EXPECT_FLOAT_EQ(added->duration(), 1.0f);
  const auto start = posed_vertices(b, sample_clip(b, *added, 0));
  const auto rest = posed_vertices(a, rest_pose(a.tree));
  for (size_t v = 0; v < rest.size(); ++v) ASSERT_LE((start[v] - rest[v]).norm(), tol) << v;
  const auto end = posed_vertices(b, sample_clip(b, *added, 1));
  for (size_t v = 0; v < expected.size(); ++v) ASSERT_LE((end[v] - expected[v]).norm(), tol) << v;
}

INSTANTIATE_TEST_SUITE_P(Assets, RoundTrip,
                         ::testing::Values("sample", "khronos/Fox.glb", "khronos/CesiumMan.glb",
                                           "khronos/SimpleSkin.gltf", "quaternius/Sheep.glb",
                                           "sketchfab/phoenix_bird.glb"),
                         [](const auto& info) {
                           std::string n = info.param;
                           for (char& c : n)
                             if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
                           return n;
                         });

// A .gltf with data-URI buffers (SimpleSkin has four) becomes a GLB whose buffers are all in the
// binary chunk: one buffer, no base64 left in the JSON.
TEST(Save, GltfWithDataUrisBecomesAGlbWithOneBinaryChunk) {
  const Asset a = load_asset_file(test::shared_path("assets/khronos/SimpleSkin.gltf"));
  const std::vector<uint8_t> glb = save_glb(a);
  ASSERT_GE(glb.size(), 28u);
  ASSERT_EQ(std::string(glb.begin(), glb.begin() + 4), "glTF");
  uint32_t json_length = 0;
  std::memcpy(&json_length, glb.data() + 12, 4);
  const std::string json_text(glb.begin() + 20, glb.begin() + 20 + json_length);
  const auto doc = nlohmann::json::parse(json_text);
  ASSERT_EQ(doc["buffers"].size(), 1u) << json_text;
  EXPECT_FALSE(doc["buffers"][0].contains("uri"));
  EXPECT_EQ(json_text.find("data:"), std::string::npos);
  uint32_t bin_type = 0;
  std::memcpy(&bin_type, glb.data() + 20 + json_length + 4, 4);
  EXPECT_EQ(bin_type, 0x004E4942u);  // "BIN\0"
  // And it is the same asset.
  expect_same_content(a, load_asset_bytes(glb, "copy.glb"));
}

// A solve can turn a joint by a fraction of a milliradian; that rotation must be written, not
// taken for rest (a lever of half the diagonal turns 1e-4 rad into 5e-5 of the diagonal).
TEST(PosedSave, KeepsRotationsOfAFractionOfAMilliradian) {
  const Asset a = make_sample_asset();
  Pose pose = rest_pose(a.tree);
  for (const auto& j : a.skeleton.joints)
    pose.local[j.node].rotation =
        (pose.local[j.node].rotation * Eigen::Quaternionf(Eigen::AngleAxisf(2e-4f, Eigen::Vector3f::UnitX()))).normalized();
  const auto expected = posed_vertices(a, pose);
  const auto rest = posed_vertices(a, rest_pose(a.tree));
  const float diagonal = bounds(expected).diagonal();
  float moved = 0;
  for (size_t v = 0; v < rest.size(); ++v) moved = std::max(moved, (expected[v] - rest[v]).norm());
  ASSERT_GT(moved, 1e-4f * diagonal);  // the pose is measurably off rest
  const Asset b = load_asset_bytes(save_posed_glb(a, pose), "posed.glb");
  const auto at_rest = posed_vertices(b, rest_pose(b.tree));
  for (size_t v = 0; v < expected.size(); ++v) ASSERT_LE((at_rest[v] - expected[v]).norm(), 1e-6f * diagonal) << v;
}

TEST(PosedSave, SeveralPosesBecomeKeyframes) {
  const Asset a = make_sample_asset();
  const AnimationClip* walk = find_clip(a, "walk");
  ASSERT_NE(walk, nullptr);
  std::vector<Pose> poses = {sample_clip(a, *walk, 0.25f), sample_clip(a, *walk, 0.5f), sample_clip(a, *walk, 0.75f)};
  SaveOptions options;
  options.clip_name = "steps";
  options.clip_duration = 3.0f;
  const Asset b = load_asset_bytes(save_posed_glb(a, poses, options), "steps.glb");
  const AnimationClip* steps = find_clip(b, "steps");
  ASSERT_NE(steps, nullptr);
  EXPECT_FLOAT_EQ(steps->end, 3.0f);
  for (const auto& ch : steps->channels) EXPECT_EQ(ch.times, (std::vector<float>{0, 1, 2, 3}));
  for (int k = 0; k < 3; ++k) {
    const auto want = posed_vertices(a, poses[k]);
    const auto got = posed_vertices(b, sample_clip(b, *steps, float(k + 1)));
    const float tol = 1e-5f * bounds(want).diagonal();
    for (size_t v = 0; v < want.size(); ++v) ASSERT_LE((got[v] - want[v]).norm(), tol) << k << " " << v;
  }
  // The nodes carry the last pose.
  const auto last = posed_vertices(b, rest_pose(b.tree));
  const auto want = posed_vertices(a, poses.back());
  for (size_t v = 0; v < want.size(); ++v) ASSERT_LE((last[v] - want[v]).norm(), 1e-5f * bounds(want).diagonal());
}

TEST(PosedSave, RejectsAPoseOfTheWrongShapeOrWithNaN) {
  const Asset a = make_sample_asset();
  Pose short_pose;
  short_pose.local.resize(3);
  EXPECT_THROW(save_posed_glb(a, short_pose), Error);
  Pose nan_pose = rest_pose(a.tree);
  nan_pose.local[2].rotation.x() = std::nanf("");
  test::expect_invalid_argument("NaN", [&] { save_posed_glb(a, nan_pose); });
  Asset no_document = a;
  no_document.document.reset();
  EXPECT_THROW(save_glb(no_document), Error);
}

TEST(PosedSave, WritesAFile) {
  const Asset a = make_sample_asset();
  const std::string path = test::temp_dir("asset-save") + "/posed.glb";
  write_file(path, save_posed_glb(a, sample_clip(a, *find_clip(a, "sit"), 1.0f)));
  const Asset b = load_asset_file(path);
  EXPECT_NE(find_clip(b, "articulate3d"), nullptr);
  EXPECT_THROW(write_file("/nonexistent-dir/x.glb", {1, 2, 3}), Error);
}

}  // namespace
}  // namespace a3d::asset
