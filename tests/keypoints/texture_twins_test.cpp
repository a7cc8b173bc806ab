// Texture twins on a crafted mesh: two mirrored quads that sample one texture square (as a left and
// a right wing would), a third quad of another texture on the same coordinates, and a flat-colour
// quad. The index must find exactly the mirrored place; resolution must move a match only when
// the twin's projection is clearly nearer its target point.
#include <gtest/gtest.h>

#include <cmath>

#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "keypoints/lifting.h"
#include "keypoints/texture_twins.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

// Quads (two triangles each) in the plane z = 0, texture coordinates (0,0)–(1,1):
// 0 at x ∈ [−0.5, −0.1] (texture 0), 1 its mirror at x ∈ [0.1, 0.5] (texture 0, u mirrored),
// 2 at y ∈ [0.3, 0.5] (texture 1), 3 below (untextured).
SourceGeometry crafted_geometry() {
  SourceGeometry g;
  auto quad = [&](Eigen::Vector3f origin, Eigen::Vector3f du, Eigen::Vector3f dv, int texture) {
    const uint32_t base = static_cast<uint32_t>(g.vertices.size());
    const Eigen::Vector2f uv[4] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
    for (int k = 0; k < 4; ++k) {
      g.vertices.push_back(origin + uv[k].x() * du + uv[k].y() * dv);
      g.texcoords.push_back(uv[k]);
    }
    for (uint32_t i : {0u, 1u, 2u, 0u, 2u, 3u}) g.indices.push_back(base + i);
    g.triangle_texture.push_back(texture);
    g.triangle_texture.push_back(texture);
  };
  const Eigen::Vector3f up(0, 0.4f, 0);
  quad({-0.5f, -0.2f, 0}, {0.4f, 0, 0}, up, 0);  // triangles 0, 1
  quad({0.5f, -0.2f, 0}, {-0.4f, 0, 0}, up, 0);  // triangles 2, 3: u runs the other way
  quad({-0.2f, 0.3f, 0}, {0.4f, 0, 0}, {0, 0.2f, 0}, 1);  // 4, 5
  quad({-0.2f, -0.5f, 0}, {0.4f, 0, 0}, {0, 0.2f, 0}, -1);  // 6, 7
  return g;
}

render::Camera front_camera() {
  render::OrbitSpec spec;
  spec.azimuths_deg = {0.0f};
  return render::orbit_cameras(spec).front();
}

TEST(TextureTwins, FindsTheMirroredPlaceAndNothingElse) {
  const SourceGeometry g = crafted_geometry();
  const TextureTwins twins(g);
  ASSERT_FALSE(twins.empty());
  const asset::SurfacePoint left{0, 0.25f, 0.25f};  // on quad 0
  const auto found = twins.twins_of(left).points;
  ASSERT_EQ(found.size(), 1u);
  EXPECT_GE(found[0].triangle, 2u);
  EXPECT_LE(found[0].triangle, 3u);
  const Eigen::Vector3f here = surface_position(g, left), there = surface_position(g, found[0]);
  EXPECT_NEAR(there.x(), -here.x(), 1e-5f);  // the mirror image, not the other texture's quad
  EXPECT_NEAR(there.y(), here.y(), 1e-5f);
  // And back again.
  const auto back = twins.twins_of(found[0]).points;
  ASSERT_EQ(back.size(), 1u);
  EXPECT_LT((surface_position(g, back[0]) - here).norm(), 1e-5f);
  // Texture 1 shares the coordinates but not the image; the flat-colour quad has no texel.
  EXPECT_TRUE(twins.twins_of({4, 0.3f, 0.3f}).points.empty());
  EXPECT_TRUE(twins.twins_of({6, 0.3f, 0.3f}).points.empty());
  EXPECT_FALSE(twins.twins_of(left).tiled);
}

TEST(TextureTwins, PointsOnAUvSeamAreOnePlaceNotTwins) {
  // The diagonal both triangles of a quad share: each triangle contains the texel, but it is the
  // same place on the surface; only the mirrored quad's point is a twin.
  const SourceGeometry g = crafted_geometry();
  const TextureTwins twins(g);
  const auto found = twins.twins_of({0, 0.5f, 0.5f}).points;  // on the diagonal of quad 0
  ASSERT_EQ(found.size(), 1u);
  EXPECT_GT(surface_position(g, found[0]).x(), 0.0f);
}

TEST(TextureTwins, WithoutTextureThereIsNothingToResolve) {
  SourceGeometry g = crafted_geometry();
  g.texcoords.clear();
  g.triangle_texture.clear();
  const TextureTwins twins(g);
  EXPECT_TRUE(twins.empty());
  EXPECT_TRUE(twins.twins_of({0, 0.25f, 0.25f}).points.empty());
  std::vector<Correspondence> pairs(1);
  pairs[0].surface = {0, 0.25f, 0.25f};
  EXPECT_EQ(resolve_texture_twins(pairs, front_camera(), g, twins), 0u);
}

class TwinResolution : public ::testing::Test {
 protected:
  SourceGeometry g = crafted_geometry();
  TextureTwins twins{g};
  render::Camera camera = front_camera();
  asset::SurfacePoint left{0, 0.25f, 0.25f};
  Eigen::Vector2f left_px = camera.project(surface_position(g, left));
  Eigen::Vector2f right_px = camera.project(surface_position(g, twins.twins_of(left).points.at(0)));

  Correspondence match_at(const Eigen::Vector2f& target_px) const {
    Correspondence c;
    c.surface = left;
    c.target_px = target_px;
    c.source_px = left_px;
    c.confidence = 0.7f;
    return c;
  }
};

TEST_F(TwinResolution, AMatchOnTheTwinsTexelMovesToTheTwin) {
  ASSERT_GT((right_px - left_px).norm(), 50.0f);  // the scene separates the twins in the image
  // The target point is the right quad's texel, moved a little (the pose changed).
  std::vector<Correspondence> pairs{match_at(right_px + Eigen::Vector2f(3, -2))};
  EXPECT_EQ(resolve_texture_twins(pairs, camera, g, twins), 1u);
  EXPECT_GE(pairs[0].surface.triangle, 2u);
  EXPECT_LT((pairs[0].source_px - right_px).norm(), 1e-3f);
  EXPECT_EQ(pairs[0].target_px, right_px + Eigen::Vector2f(3, -2));  // the observation stays
  EXPECT_FLOAT_EQ(pairs[0].confidence, 0.7f);
}

TEST_F(TwinResolution, AMatchStaysWhereTheLeastMotionIsNotClear) {
  const Eigen::Vector2f middle = 0.5f * (left_px + right_px);
  std::vector<Correspondence> pairs{match_at(left_px + Eigen::Vector2f(4, 1)),  // its own place
                                    match_at(middle),                          // either twin
                                    match_at(0.4f * left_px + 0.6f * right_px)};  // nearer, not clearly
  EXPECT_EQ(resolve_texture_twins(pairs, camera, g, twins), 0u);
  for (const auto& c : pairs) EXPECT_EQ(c.surface.triangle, left.triangle);
  // A looser rule moves the last one.
  TwinResolutionOptions loose;
  loose.nearer_ratio = 0.9f;
  EXPECT_EQ(resolve_texture_twins(pairs, camera, g, twins, loose), 1u);
  EXPECT_GE(pairs[2].surface.triangle, 2u);
}

TEST_F(TwinResolution, SwitchedOffNothingMoves) {
  std::vector<Correspondence> pairs{match_at(right_px)};
  TwinResolutionOptions off;
  off.enabled = false;
  EXPECT_EQ(resolve_texture_twins(pairs, camera, g, twins, off), 0u);
  EXPECT_EQ(pairs[0].surface.triangle, left.triangle);
}

// A tiled texture: 10 000 quads in a row, each on the whole atlas. The index stays small (every
// triangle spans every cell of a fine grid, which would be 20 000 × 141² entries), a point's
// texel is reported as a tiling rather than listed, and resolution leaves the match alone.
TEST(TextureTwins, ATilingIsReportedAndLeftAlone) {
  SourceGeometry g;
  constexpr int kQuads = 10000;
  for (int q = 0; q < kQuads; ++q) {
    const uint32_t base = static_cast<uint32_t>(g.vertices.size());
    const float x = -0.5f + q * (1.0f / kQuads);
    const Eigen::Vector2f uv[4] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
    for (int k = 0; k < 4; ++k) {
      g.vertices.emplace_back(x + uv[k].x() * 0.8f / kQuads, -0.2f + 0.4f * uv[k].y(), 0.0f);
      g.texcoords.push_back(uv[k]);
    }
    for (uint32_t i : {0u, 1u, 2u, 0u, 2u, 3u}) g.indices.push_back(base + i);
    g.triangle_texture.insert(g.triangle_texture.end(), {0, 0});
  }
  const TextureTwins twins(g, 1e-5f);
  const auto found = twins.twins_of({0, 0.25f, 0.25f});
  EXPECT_TRUE(found.tiled);
  EXPECT_TRUE(found.points.empty());
  Correspondence c;
  c.surface = {0, 0.25f, 0.25f};
  const render::Camera camera = front_camera();
  c.target_px = camera.project(surface_position(g, {2 * (kQuads - 1), 0.25f, 0.25f}));  // the last quad's texel
  std::vector<Correspondence> pairs{c};
  EXPECT_EQ(resolve_texture_twins(pairs, camera, g, twins), 0u);
  EXPECT_EQ(pairs[0].surface.triangle, 0u);
}

TEST(TextureTwins, BadInputIsRejectedWithTheProblemNamed) {
  SourceGeometry g = crafted_geometry();
  test::expect_invalid_argument("min separation", [&] { TextureTwins(g, 0.0f); });
  g.texcoords.pop_back();
  test::expect_invalid_argument("texture coordinates for", [&] { TextureTwins{g}; });
  g = crafted_geometry();
  g.triangle_texture.pop_back();
  test::expect_invalid_argument("triangle textures for", [&] { TextureTwins{g}; });
  g = crafted_geometry();
  g.texcoords[1].x() = std::nanf("");
  test::expect_invalid_argument("non-finite texture coordinate", [&] { TextureTwins{g}; });
  g = crafted_geometry();
  const TextureTwins twins(g);
  std::vector<Correspondence> pairs(1);
  for (const float ratio : {0.0f, 1.5f, std::nanf("")}) {
    TwinResolutionOptions o;
    o.nearer_ratio = ratio;
    test::expect_invalid_argument("nearer ratio", [&] { resolve_texture_twins(pairs, front_camera(), g, twins, o); });
  }
}

TEST(SourceGeometry, CarriesTheColourTextureMappingOfTexturedMaterialsOnly) {
  asset::Asset a = asset::make_sample_asset();
  const asset::Pose rest = asset::rest_pose(a.tree);
  const render::Framing framing = render::rest_framing(a);
  const SourceGeometry g = source_geometry(a, rest, framing);
  ASSERT_EQ(g.vertices.size(), a.mesh.positions.size());
  EXPECT_EQ(g.indices, a.mesh.indices);
  EXPECT_LT((g.vertices[0] - framing.apply(a.mesh.positions[0])).norm(), 1e-4f);  // the rest pose, framed
  // The sample's one material samples its procedural texture: every triangle is textured.
  EXPECT_EQ(g.texcoords, a.mesh.uv0);
  EXPECT_EQ(g.triangle_texture, std::vector<int>(a.mesh.triangle_count(), 0));
  // Without a texture image no mapping is attached, whatever the coordinates.
  for (auto& m : a.materials) m.base_color_texture = -1;
  const SourceGeometry flat = source_geometry(a, rest, framing);
  EXPECT_EQ(flat.vertices.size(), g.vertices.size());
  EXPECT_TRUE(flat.texcoords.empty());
  EXPECT_TRUE(flat.triangle_texture.empty());
}

}  // namespace
}  // namespace a3d::keypoints
