// One camera, three consumers: the rasteriser's matrices, the solver's projection and the UNet's
// 16-float vector. Checked against the reference get_camera goldens and docs/cameras.md.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include <nlohmann/json.hpp>

#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "render/camera.h"
#include "support/test_support.h"

namespace a3d {
namespace {

using render::Camera;

// Just enough safetensors (8-byte little-endian header length, JSON header, raw data) for F32.
std::map<std::string, std::vector<float>> read_f32_safetensors(const std::string& path,
                                                               std::map<std::string, std::vector<int64_t>>* shapes) {
  const std::vector<unsigned char> bytes = test::read_file(path);
  uint64_t n = 0;
  std::memcpy(&n, bytes.data(), 8);
  const auto header = nlohmann::json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<long>(n));
  std::map<std::string, std::vector<float>> out;
  for (auto& [name, info] : header.items()) {
    if (name == "__metadata__") continue;
    EXPECT_EQ(info["dtype"], "F32") << name;
    const size_t begin = info["data_offsets"][0], end = info["data_offsets"][1];
    std::vector<float> v((end - begin) / 4);
    std::memcpy(v.data(), bytes.data() + 8 + n + begin, end - begin);
    out[name] = v;
    (*shapes)[name] = info["shape"].get<std::vector<int64_t>>();
  }
  return out;
}

void expect_close(const std::array<float, 16>& got, const float* want, const std::string& what) {
  for (int i = 0; i < 16; ++i)
    EXPECT_LE(std::abs(got[i] - want[i]), 1e-6 + 1e-6 * std::abs(want[i])) << what << " element " << i;
}

TEST(Camera, VectorsEqualTheReferenceGetCamera) {
  struct Recipe { const char* name; int frames; float elevation, start, span; bool blender; };
  const Recipe recipes[] = {{"cam_f1_e15_a0", 1, 15, 0, 360, true},   {"cam_f4_e0_a0", 4, 0, 0, 360, true},
                            {"cam_f4_e15_a0", 4, 15, 0, 360, true},   {"cam_f4_e15_a0_opengl", 4, 15, 0, 360, false},
                            {"cam_f4_e15_a90", 4, 15, 90, 360, true}, {"cam_f4_e30_a45_span180", 4, 30, 45, 180, true},
                            {"cam_f8_e15_a0", 8, 15, 0, 360, true}};
  std::map<std::string, std::vector<int64_t>> shapes;
  const auto golden = read_f32_safetensors(test::shared_path("goldens/common/camera.safetensors"), &shapes);
  ASSERT_EQ(golden.size(), std::size(recipes));
  for (const Recipe& r : recipes) {
    SCOPED_TRACE(r.name);
    ASSERT_TRUE(golden.count(r.name));
    ASSERT_EQ(shapes[r.name], (std::vector<int64_t>{r.frames, 16}));
    for (int i = 0; i < r.frames; ++i) {
      const float az = r.start + i * r.span / r.frames;
      const Camera cam = render::orbit_camera(r.elevation, az, 2.5f, 40.0f, 64, 64);
      const float* want = golden.at(r.name).data() + 16 * i;
      if (r.blender) {
        expect_close(render::mvdream_camera_vector(r.elevation, az), want, "closed form");
        expect_close(render::mvdream_camera_vector(cam), want, "from the camera pose");
        expect_close(cam.conditioning, want, "orbit camera conditioning");
      } else {
        // Without the Blender flip: the Y-up camera-to-world with unit translation (§6 step 2).
        Eigen::Matrix4d c2w = cam.world_to_camera.cast<double>().inverse();
        c2w.topRightCorner<3, 1>().normalize();
        std::array<float, 16> m;
        for (int k = 0; k < 16; ++k) m[k] = static_cast<float>(c2w(k / 4, k % 4));
        expect_close(m, want, "OpenGL camera-to-world");
      }
    }
  }
}

TEST(Camera, VectorsEqualTheSpecTable) {
  // docs/cameras.md ("MVDream camera vector"), get_camera(4, 15, 0).
  const float s = 0.258819f, c = 0.965926f;
  const float rows[4][16] = {{1, 0, 0, 0, 0, s, -c, -c, 0, c, s, s, 0, 0, 0, 1},
                             {0, -s, c, c, 1, 0, 0, 0, 0, c, s, s, 0, 0, 0, 1},
                             {-1, 0, 0, 0, 0, -s, c, c, 0, c, s, s, 0, 0, 0, 1},
                             {0, s, -c, -c, -1, 0, 0, 0, 0, c, s, s, 0, 0, 0, 1}};
  for (int i = 0; i < 4; ++i) {
    const auto v = render::mvdream_camera_vector(15.0f, 90.0f * i);
    for (int k = 0; k < 16; ++k) EXPECT_NEAR(v[k], rows[i][k], 1e-6) << "view " << i << " element " << k;
  }
}

TEST(Camera, ReferenceViewsPairMirroredConditioning) {
  // docs/cameras.md ("Reference view set"): view v renders at φ = (180 − az_v) mod 360 and is
  // conditioned on az_v.
  const std::vector<Camera> cams = render::reference_views(8, 256);
  const float phis[8] = {45, 0, 315, 270, 225, 180, 135, 90};
  for (int v = 0; v < 8; ++v) {
    const double phi = phis[v] * M_PI / 180.0;
    EXPECT_LT((cams[v].position() - Eigen::Vector3f(2.5 * std::sin(phi), 0, 2.5 * std::cos(phi))).norm(), 1e-5) << v;
    const auto want = render::mvdream_camera_vector(15.0f, 135.0f + 45.0f * v);
    expect_close(cams[v].conditioning, want.data(), "conditioning of view " + std::to_string(v));
    EXPECT_FLOAT_EQ(cams[v].fov_y_deg, 28.84f);
  }
}

TEST(Camera, ProjectionMatrixAndPixelMappingAgree) {
  // docs/cameras.md ("Projection and pixels"): u = (x_ndc + 1)·W/2, v = (y_ndc + 1)·H/2 with the
  // y-down matrix.
  const Camera cam = render::orbit_camera(20.0f, 75.0f, 2.5f, 28.84f, 320, 240);
  const Eigen::Matrix4f P = cam.projection();
  EXPECT_NEAR(P(0, 0) * static_cast<float>(std::tan(28.84 * M_PI / 360.0)) * 320.0f / 240.0f, 1.0f, 1e-5);
  EXPECT_LT(P(1, 1), 0.0f);
  for (const Eigen::Vector3f p : {Eigen::Vector3f(0.1f, 0.2f, -0.3f), Eigen::Vector3f(-0.4f, 0.0f, 0.25f)}) {
    const Eigen::Vector4f clip = P * cam.world_to_camera * p.homogeneous();
    const Eigen::Vector2f ndc = clip.head<2>() / clip.w();
    const Eigen::Vector2f px((ndc.x() + 1) * 160.0f, (ndc.y() + 1) * 120.0f);
    EXPECT_LT((px - cam.project(p)).norm(), 1e-3f);
    EXPECT_NEAR(cam.depth(p), clip.w(), 1e-5f);
  }
  // The world origin projects to the image centre; +Y world goes up the image.
  EXPECT_LT((cam.project(Eigen::Vector3f::Zero()) - Eigen::Vector2f(160, 120)).norm(), 1e-3f);
  EXPECT_LT(cam.project(Eigen::Vector3f(0, 0.3f, 0)).y(), 120.0f);
}

TEST(Camera, FramingPutsTheRestBoxInTheUnitCube) {
  asset::Bounds b;
  b.extend({-3, 1, 2});
  b.extend({5, 2, 4});
  const render::Framing f = render::Framing::unit_cube(b);
  EXPECT_LT((f.apply({-3, 1, 2}) - Eigen::Vector3f(-0.5f, -0.0625f, -0.125f)).norm(), 1e-6f);
  EXPECT_LT((f.apply({5, 2, 4}) - Eigen::Vector3f(0.5f, 0.0625f, 0.125f)).norm(), 1e-6f);
  EXPECT_TRUE((f.matrix() * Eigen::Vector4f(5, 2, 4, 1)).head<3>().isApprox(f.apply({5, 2, 4})));
  asset::Bounds empty;
  EXPECT_THROW(render::Framing::unit_cube(empty), Error);
}

// rest_framing is the framing every stage renders and solves under: the rest pose's bounding box,
// scaled so its longest side is 1 and centred on the origin the reference cameras look at.
TEST(Camera, RestFramingPutsTheRestPoseInTheUnitCube) {
  const asset::Asset a = asset::make_sample_asset();
  const render::Framing f = render::rest_framing(a);
  asset::Bounds framed;
  for (const Eigen::Vector3f& p : asset::posed_vertices(a, asset::rest_pose(a.tree))) framed.extend(f.apply(p));
  EXPECT_NEAR(framed.size().maxCoeff(), 1.0f, 1e-5f);
  EXPECT_LT(framed.center().norm(), 1e-5f);
}

// One reference lens: the default orbit spec and the reference view set use the same distance
// and field of view.
TEST(Camera, DefaultCamerasUseTheReferenceLens) {
  EXPECT_EQ(render::OrbitSpec().distance, render::kReferenceDistance);
  EXPECT_EQ(render::OrbitSpec().fov_y_deg, render::kReferenceFovYDeg);
  EXPECT_EQ(Camera().fov_y_deg, render::kReferenceFovYDeg);
  for (const Camera& c : render::reference_views(4, 64)) {
    EXPECT_NEAR(c.position().norm(), render::kReferenceDistance, 1e-5f);
    EXPECT_EQ(c.fov_y_deg, render::kReferenceFovYDeg);
  }
}

TEST(Camera, OrbitSpecRejectsBadInput) {
  render::OrbitSpec s;
  EXPECT_THROW(render::orbit_cameras(s), Error);  // no views
  s.azimuths_deg = {0, std::nanf("")};
  EXPECT_THROW(render::orbit_cameras(s), Error);
  s.azimuths_deg = {0};
  s.width = 0;
  EXPECT_THROW(render::orbit_cameras(s), Error);
}

}  // namespace
}  // namespace a3d
