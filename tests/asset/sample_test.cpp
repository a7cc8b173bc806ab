// The embedded quadruped: skeleton, size, rest stance, clips and texture richness.
#include <algorithm>
#include <set>

#include <gtest/gtest.h>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "support/test_support.h"

namespace a3d::asset {
namespace {

class Sample : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { asset_ = new Asset(make_sample_asset()); }
  static void TearDownTestSuite() { delete asset_; }
  static const Asset& a() { return *asset_; }
  static Asset* asset_;
};
Asset* Sample::asset_ = nullptr;

TEST_F(Sample, HasTheDocumentedSkeleton) {
  const Skeleton& s = a().skeleton;
  EXPECT_EQ(s.joints.size(), 23u);
  for (const char* name : {"root", "spine_1", "spine_2", "spine_3", "neck_1", "neck_2", "head", "tail_1", "tail_2",
                           "tail_3", "tail_4"})
    EXPECT_GE(s.find(name), 0) << name;
  for (const char* leg : {"front_left", "front_right", "back_left", "back_right"})
    for (int k = 1; k <= 3; ++k) {
      const std::string name = std::string("leg_") + leg + "_" + std::to_string(k);
      const int j = s.find(name);
      ASSERT_GE(j, 0) << name;
      const std::string parent = k > 1 ? std::string("leg_") + leg + "_" + std::to_string(k - 1)
                                       : (std::string(leg).rfind("front", 0) == 0 ? "spine_3" : "spine_1");
      EXPECT_EQ(s.joints[s.joints[j].parent].name, parent) << name;
    }
  EXPECT_EQ(s.joints[s.find("head")].parent, s.find("neck_2"));
  EXPECT_EQ(s.joints[s.find("tail_4")].parent, s.find("tail_3"));
  EXPECT_EQ(s.joints[s.find("root")].parent, -1);
}

TEST_F(Sample, StandsOnTheGroundFacingPlusZWithAModerateTriangleCount) {
  EXPECT_GE(a().mesh.triangle_count(), 2000u);
  EXPECT_LE(a().mesh.triangle_count(), 10000u);
  const Bounds b = bounds(posed_vertices(a(), rest_pose(a().tree)));
  EXPECT_NEAR(b.min.y(), 0.0f, 0.02f);
  EXPECT_GT(b.size().z(), b.size().x());  // long along z
  const auto joints = joint_positions(a(), rest_pose(a().tree));
  EXPECT_GT(joints[a().skeleton.find("head")].z(), 0.8f);
  EXPECT_LT(joints[a().skeleton.find("tail_4")].z(), -1.2f);
  EXPECT_GT(joints[a().skeleton.find("leg_front_left_1")].x(), 0.0f);  // +x is the animal's left
  EXPECT_TRUE(a().warnings.empty());
  ASSERT_EQ(a().mesh.uv0.size(), a().mesh.vertex_count());
  ASSERT_EQ(a().materials.size(), 1u);
  EXPECT_EQ(a().materials[0].base_color_texture, 0);
}

// No joint is named with a zero weight (what the Khronos validator reports as
// ACCESSOR_JOINTS_USED_ZERO_WEIGHT, 34 times before): unused slots are joint 0, weight 0, and a
// joint appears at most once per vertex.
TEST_F(Sample, WritesNoZeroWeightJointInfluences) {
  const SkinnedMesh& m = a().mesh;
  ASSERT_EQ(m.joints.size(), m.vertex_count());
  size_t zero_slots = 0;
  for (size_t v = 0; v < m.vertex_count(); ++v) {
    std::set<uint16_t> used;
    for (int k = 0; k < m.influences; ++k) {
      if (m.weights[v][k] == 0.0f) {
        EXPECT_EQ(m.joints[v][k], 0) << "vertex " << v << " slot " << k;
        ++zero_slots;
      } else {
        EXPECT_TRUE(used.insert(m.joints[v][k]).second) << "vertex " << v << " names a joint twice";
      }
    }
  }
  EXPECT_GT(zero_slots, 0u);  // most vertices have fewer than four influences: the padding is there
}

TEST_F(Sample, EveryJointMovesSomeVertices) {
  std::vector<float> influence(a().skeleton.joints.size(), 0.0f);
  for (size_t v = 0; v < a().mesh.vertex_count(); ++v)
    for (int k = 0; k < 4; ++k) influence[a().mesh.joints[v][k]] += a().mesh.weights[v][k];
  for (size_t j = 1; j < influence.size(); ++j)  // the root moves everything through its children
    EXPECT_GT(influence[j], 5.0f) << a().skeleton.joints[j].name;
}

TEST_F(Sample, WalkLoopsAndSitLowersTheHips) {
  const AnimationClip* walk = find_clip(a(), "walk");
  const AnimationClip* sit = find_clip(a(), "sit");
  ASSERT_NE(walk, nullptr);
  ASSERT_NE(sit, nullptr);
  EXPECT_FLOAT_EQ(walk->duration(), 1.0f);
  EXPECT_FLOAT_EQ(sit->duration(), 1.0f);
  const auto w0 = posed_vertices(a(), sample_clip(a(), *walk, 0));
  const auto w1 = posed_vertices(a(), sample_clip(a(), *walk, 1));
  const auto wmid = posed_vertices(a(), sample_clip(a(), *walk, 0.25f));
  float loop = 0, moved = 0;
  for (size_t v = 0; v < w0.size(); ++v) {
    loop = std::max(loop, (w0[v] - w1[v]).norm());
    moved = std::max(moved, (w0[v] - wmid[v]).norm());
  }
  EXPECT_LT(loop, 1e-5f);
  EXPECT_GT(moved, 0.1f);
  const int hips = a().skeleton.find("spine_1"), head = a().skeleton.find("head");
  const auto rest = joint_positions(a(), rest_pose(a().tree));
  const auto seated = joint_positions(a(), sample_clip(a(), *sit, 1));
  EXPECT_LT(seated[hips].y(), rest[hips].y() - 0.2f);
  EXPECT_GT(seated[head].y(), rest[head].y());  // the front rises relative to the hips
  // Sitting must not push the body through the ground much.
  EXPECT_GT(bounds(posed_vertices(a(), sample_clip(a(), *sit, 1))).min.y(), -0.15f);
}

TEST_F(Sample, TextureIsRichAndDoesNotRepeat) {
  ASSERT_EQ(a().textures.size(), 1u);
  const Texture& t = a().textures[0];
  ASSERT_EQ(t.width, 512);
  // Many distinct colours, and no two 32×32 blocks alike (no tiling a matcher could confuse).
  std::set<uint32_t> colours;
  for (size_t p = 0; p < t.rgba.size(); p += 4)
    colours.insert(uint32_t(t.rgba[p]) << 16 | uint32_t(t.rgba[p + 1]) << 8 | t.rgba[p + 2]);
  EXPECT_GT(colours.size(), 20000u);
  auto block = [&](int bx, int by) {
    std::vector<int> v;
    for (int y = 0; y < 32; ++y)
      for (int x = 0; x < 32; ++x) v.push_back(t.rgba[((by * 32 + y) * t.width + bx * 32 + x) * 4 + 1]);
    return v;
  };
  double min_diff = 1e9;
  for (int a1 = 0; a1 < 16; a1 += 3)
    for (int b1 = 0; b1 < 16; b1 += 3)
      for (int a2 = 0; a2 < 16; a2 += 2)
        for (int b2 = 1; b2 < 16; b2 += 2) {
          if (a1 == a2 && b1 == b2) continue;
          const auto p = block(a1, b1), q = block(a2, b2);
          double d = 0;
          for (size_t i = 0; i < p.size(); ++i) d += std::abs(p[i] - q[i]);
          min_diff = std::min(min_diff, d / p.size());
        }
  EXPECT_GT(min_diff, 10.0);
  // High local contrast: the mean absolute difference between horizontal neighbours.
  double grad = 0;
  for (int y = 0; y < t.height; ++y)
    for (int x = 1; x < t.width; ++x) grad += std::abs(t.rgba[(y * t.width + x) * 4 + 1] - t.rgba[(y * t.width + x - 1) * 4 + 1]);
  EXPECT_GT(grad / (t.height * (t.width - 1)), 6.0);
}

TEST_F(Sample, IsDeterministicAndSeeded) {
  EXPECT_EQ(make_sample_glb(), make_sample_glb());
  test::keep_glb(make_sample_glb(), "sample");  // for the glTF validator (scripts/test)
  SampleOptions other;
  other.seed = 2;
  EXPECT_NE(make_sample_glb(other), make_sample_glb());
}

}  // namespace
}  // namespace a3d::asset
