// Every shared asset loads, with the counts and facts measured in shared/assets/SOURCES.md, and
// its skinned vertices under every clip agree with the independent reference reader.
#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "core/sha256.h"
#include "reference_gltf.h"
#include "support/test_support.h"

namespace a3d::asset {
namespace {

namespace ref = a3d::test::ref;

struct Expected {
  const char* path;
  size_t tris, verts, joints, clips, textures;
  Eigen::Vector3f bbox_size;  // rest pose, from SOURCES.md (3-4 significant digits)
};

// The summary table of SOURCES.md (textures: decoded images).
const Expected kAssets[] = {
    {"khronos/Fox.glb", 576, 1728, 24, 3, 1, {25.19f, 79.03f, 154.7f}},
    {"khronos/CesiumMan.glb", 4672, 3273, 19, 1, 1, {1.138f, 1.507f, 0.312f}},
    {"khronos/RiggedFigure.glb", 256, 370, 19, 1, 0, {1.179f, 1.450f, 0.326f}},
    {"khronos/SimpleSkin.gltf", 8, 10, 2, 1, 0, {1, 2, 0}},
    {"quaternius/Horse.glb", 2182, 4400, 50, 13, 0, {1.411f, 4.834f, 5.691f}},
    {"quaternius/Deer.glb", 2096, 4276, 46, 13, 0, {1.448f, 4.316f, 4.394f}},
    {"quaternius/ShibaInu.glb", 1950, 3966, 46, 12, 0, {1.071f, 3.089f, 4.165f}},
    {"quaternius/Fox.glb", 1848, 3752, 51, 12, 0, {1.122f, 2.692f, 5.591f}},
    {"quaternius/Alpaca.glb", 2060, 4156, 46, 13, 0, {1.265f, 5.427f, 4.276f}},
    {"quaternius/Sheep.glb", 2528, 2088, 16, 8, 1, {0.982f, 1.577f, 2.577f}},
    {"quaternius/Frog.glb", 4920, 9840, 28, 4, 0, {3.507f, 1.433f, 3.185f}},
    {"quaternius/Chicken.glb", 2904, 1651, 4, 9, 0, {2.349f, 2.362f, 2.102f}},
    {"sketchfab/phoenix_bird.glb", 4064, 3485, 89, 1, 4, {886.4f, 673.0f, 486.3f}},
};

class SharedAsset : public ::testing::TestWithParam<Expected> {};

TEST_P(SharedAsset, LoadsWithTheDocumentedCounts) {
  const Expected& e = GetParam();
  const Asset a = load_asset_file(test::shared_path(std::string("assets/") + e.path));
  EXPECT_EQ(a.mesh.triangle_count(), e.tris);
  EXPECT_EQ(a.mesh.vertex_count(), e.verts);
  EXPECT_EQ(a.skeleton.joints.size(), e.joints);
  EXPECT_EQ(a.clips.size(), e.clips);
  size_t decoded = 0;
  for (const auto& t : a.textures) decoded += t.width > 0 && t.rgba.size() == size_t(t.width) * t.height * 4;
  EXPECT_EQ(decoded, e.textures);
  EXPECT_EQ(a.mesh.normals.size(), a.mesh.vertex_count());
  EXPECT_EQ(a.mesh.joints.size(), a.mesh.vertex_count());
  EXPECT_EQ(a.mesh.influences, 4);  // SOURCES.md: one JOINTS_0/WEIGHTS_0 pair everywhere
  for (const auto& w : a.mesh.weights) {
    float sum = 0;
    for (float x : w) sum += x;
    ASSERT_NEAR(sum, 1.0f, 1e-5f);
  }
  for (const auto& n : a.mesh.normals) ASSERT_NEAR(n.norm(), 1.0f, 1e-4f);
  // The content hash is the file's SHA-256, the same digest the server's asset store files it by.
  const std::vector<unsigned char> file = test::read_file(test::shared_path(std::string("assets/") + e.path));
  EXPECT_EQ(a.content_hash, a3d::sha256_hex(std::span<const uint8_t>(file.data(), file.size())));
  const Bounds b = bounds(posed_vertices(a, rest_pose(a.tree)));
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(b.size()[k], e.bbox_size[k], 0.002f * e.bbox_size.maxCoeff()) << k;
}

// What the Khronos validator reports as an error in inputs we accept is a warning here:
// quaternius' rigs name a skin.skeleton that 8 of the Horse's 50 joints are not under.
TEST(SharedAssetWarnings, ValidatorErrorsOfAcceptedInputsAreReportedNotRefused) {
  const Asset horse = load_asset_file(test::shared_path("assets/quaternius/Horse.glb"));
  bool reported = false;
  for (const std::string& w : horse.warnings)
    reported |= w.find("SKIN_SKELETON_INVALID") != std::string::npos && w.find("8 of 50") != std::string::npos;
  EXPECT_TRUE(reported);
  for (const std::string& w : load_asset_file(test::shared_path("assets/khronos/Fox.glb")).warnings)
    EXPECT_EQ(w.find("SKIN_SKELETON_INVALID"), std::string::npos) << w;
  // The phoenix's animation accessors carry a byte stride (ANIMATION_SAMPLER_ACCESSOR_WITH_BYTESTRIDE).
  bool strided = false;
  for (const std::string& w : load_asset_file(test::shared_path("assets/sketchfab/phoenix_bird.glb")).warnings)
    strided |= w.find("ANIMATION_SAMPLER_ACCESSOR_WITH_BYTESTRIDE") != std::string::npos;
  EXPECT_TRUE(strided);
}

TEST_P(SharedAsset, SkinnedVerticesMatchTheIndependentReference) {
  const Expected& e = GetParam();
  const std::string path = test::shared_path(std::string("assets/") + e.path);
  const Asset a = load_asset_file(path);
  const ref::Gltf g = ref::load(path);
  const float diag = bounds(posed_vertices(a, rest_pose(a.tree))).diagonal();
  ASSERT_GT(diag, 0);
  auto compare = [&](int clip, double time, const Pose& pose) {
    const auto mine = posed_vertices(a, pose);
    const auto theirs = ref::skin(g, ref::global_matrices(g, ref::local_matrices(g, clip, time)));
    double worst = 0;
    size_t corners = 0;
    for (const auto& sub : a.mesh.submeshes) {
      const ref::SkinnedPrimitive* rp = nullptr;
      for (const auto& p : theirs)
        if (p.node == sub.node && p.primitive == sub.gltf_primitive) rp = &p;
      ASSERT_NE(rp, nullptr);
      ASSERT_EQ(rp->indices.size(), sub.index_count);
      for (uint32_t i = 0; i < sub.index_count; ++i) {
        const Eigen::Vector3d m = mine[a.mesh.indices[sub.first_index + i]].cast<double>();
        worst = std::max(worst, (m - rp->positions[rp->indices[i]]).norm());
        ++corners;
      }
    }
    EXPECT_EQ(corners, 3 * a.mesh.triangle_count());
    EXPECT_LE(worst, 1e-5 * diag) << "clip " << clip << " t=" << time;
  };
  compare(-1, 0, rest_pose(a.tree));
  for (size_t c = 0; c < a.clips.size(); ++c) {
    const AnimationClip& clip = a.clips[c];
    for (double f : {0.0, 0.37, 0.71, 1.0}) {
      const float t = clip.start + float(f) * clip.duration();
      compare(int(c), t, sample_clip(a, clip, t));
    }
  }
}

// The refinement's rolled starts move a whole posed skeleton rigidly by its roots; rigs with
// several roots (the quaternius IK controllers) must move as one body with it.
TEST_P(SharedAsset, MovedRigidlyMovesEveryVertexByTheMotion) {
  const Expected& e = GetParam();
  const Asset a = load_asset_file(test::shared_path(std::string("assets/") + e.path));
  const float diag = bounds(posed_vertices(a, rest_pose(a.tree))).diagonal();
  const Pose pose = a.clips.empty() ? rest_pose(a.tree) : sample_clip(a, a.clips[0], a.clips[0].start + 0.37f * a.clips[0].duration());
  const auto before = posed_vertices(a, pose);
  Eigen::Isometry3f motion = Eigen::Isometry3f::Identity();
  motion.translate(Eigen::Vector3f(0.1f, -0.2f, 0.3f) * diag)
      .rotate(Eigen::AngleAxisf(1.2f, Eigen::Vector3f(1, 2, -0.5f).normalized()));
  const Pose moved = moved_rigidly(a, pose, motion);
  const auto after = posed_vertices(a, moved);
  ASSERT_EQ(after.size(), before.size());
  double worst = 0;
  for (size_t i = 0; i < before.size(); ++i) worst = std::max(worst, double((after[i] - motion * before[i]).norm()));
  EXPECT_LE(worst, 1e-4 * diag);
  // Only the skeleton roots' local transforms change.
  size_t changed = 0;
  for (size_t n = 0; n < pose.local.size(); ++n) changed += !(pose.local[n] == moved.local[n]);
  size_t roots = 0;
  for (const auto& j : a.skeleton.joints) roots += j.parent < 0;
  EXPECT_GE(changed, 1u);
  EXPECT_LE(changed, roots);

  // Turned onto its side, it still stands on the rest pose's floor.
  const Pose turned = turned_on_floor(a, pose, Eigen::Quaternionf(Eigen::AngleAxisf(1.5f, Eigen::Vector3f::UnitX())));
  const Bounds rest_bounds = bounds(posed_vertices(a, rest_pose(a.tree)));
  EXPECT_NEAR(bounds(posed_vertices(a, turned)).min.y(), rest_bounds.min.y(), 1e-4 * diag);
}

INSTANTIATE_TEST_SUITE_P(Assets, SharedAsset, ::testing::ValuesIn(kAssets), [](const auto& info) {
  std::string n = info.param.path;
  for (char& c : n)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return n;
});

TEST(SharedAssetFacts, ClipNamesAndDurations) {
  const Asset fox = load_asset_file(test::shared_path("assets/khronos/Fox.glb"));
  ASSERT_NE(find_clip(fox, "Walk"), nullptr);
  EXPECT_NEAR(find_clip(fox, "Walk")->duration(), 0.708f, 0.001f);
  EXPECT_NEAR(find_clip(fox, "Survey")->duration(), 3.417f, 0.001f);
  const Asset cesium = load_asset_file(test::shared_path("assets/khronos/CesiumMan.glb"));
  EXPECT_NEAR(cesium.clips.at(0).start, 0.042f, 0.001f);
  EXPECT_NEAR(cesium.clips.at(0).end, 2.0f, 0.001f);
  const Asset horse = load_asset_file(test::shared_path("assets/quaternius/Horse.glb"));
  const AnimationClip* gallop = find_clip(horse, "Gallop");  // stored as "AnimalArmature|Gallop"
  ASSERT_NE(gallop, nullptr);
  EXPECT_EQ(gallop->name, "AnimalArmature|Gallop");
  EXPECT_NEAR(gallop->duration(), 0.583f, 0.001f);
  EXPECT_EQ(find_clip(horse, "Moonwalk"), nullptr);
  const Asset simple = load_asset_file(test::shared_path("assets/khronos/SimpleSkin.gltf"));
  EXPECT_EQ(simple.clips.at(0).name, "clip_0");  // unnamed in the file
  EXPECT_NEAR(simple.clips.at(0).duration(), 5.5f, 1e-4f);
  const Asset sheep = load_asset_file(test::shared_path("assets/quaternius/Sheep.glb"));
  EXPECT_EQ(sheep.mesh.colors.size(), sheep.mesh.vertex_count());
  EXPECT_EQ(sheep.mesh.uv0.size(), sheep.mesh.vertex_count());
}

TEST(SharedAssetFacts, HeadJointsFaceTheDocumentedWay) {
  const Asset fox = load_asset_file(test::shared_path("assets/khronos/Fox.glb"));
  const int head = fox.skeleton.find("b_Head_05");
  ASSERT_GE(head, 0);
  const Eigen::Vector3f p = joint_positions(fox, rest_pose(fox.tree))[head];
  EXPECT_NEAR(p.y(), 60.7f, 0.1f);
  EXPECT_NEAR(p.z(), 36.2f, 0.1f);
}

}  // namespace
}  // namespace a3d::asset
