// The Vulkan renderer against a CPU reference: silhouettes, surface lifting, skinning, errors.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <random>
#include <thread>

#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "reference_raster.h"
#include "render/camera.h"
#include "render/renderer.h"
#include "support/test_support.h"
#include "support/expect_error.h"
#include "test_meshes.h"

namespace a3d {
namespace {

using render::Camera;
using render::Framing;
using render::Renderer;
using render::ViewImages;

Renderer& shared_renderer() {
  static std::unique_ptr<Renderer> r = [] {
    render::RendererConfig config;
    config.max_image_size = 1024;
    return Renderer::create(config);
  }();
  return *r;
}

Framing rest_framing(const asset::Asset& a) {
  return render::rest_framing(a);
}

std::vector<Eigen::Vector3f> framed_vertices(const asset::Asset& a, const asset::Pose& pose, const Framing& f) {
  std::vector<Eigen::Vector3f> v = a.skeleton.joints.empty() ? a.mesh.positions : asset::posed_vertices(a, pose);
  for (auto& p : v) p = f.apply(p);
  return v;
}

// Views from above and below as well as the reference ring, so that no side goes untested.
std::vector<Camera> test_views(int size) {
  std::vector<Camera> cams = render::reference_views(8, size);
  cams.push_back(render::orbit_camera(35.0f, 20.0f, 2.5f, 28.84f, size, size));
  cams.push_back(render::orbit_camera(-40.0f, 200.0f, 2.2f, 40.0f, size, size));
  return cams;
}

const char* kAssets[] = {"khronos/Fox.glb", "khronos/CesiumMan.glb", "quaternius/Horse.glb",
                         "khronos/RiggedFigure.glb"};

asset::Asset load(const std::string& rel) { return asset::load_asset_file(test::shared_path("assets/" + rel)); }

// Checks every buffer of `views` against the CPU reference of `world` and the lifting contract.
void check_views(const std::vector<ViewImages>& views, const std::vector<Camera>& cams,
                 const std::vector<Eigen::Vector3f>& world, const std::vector<uint32_t>& indices,
                 double min_iou, const std::string& what) {
  std::mt19937 rng(1234);
  for (size_t v = 0; v < cams.size(); ++v) {
    SCOPED_TRACE(what + " view " + std::to_string(v));
    const ViewImages& im = views[v];
    const test::ReferenceImage ref = test::reference_rasterize(world, indices, cams[v]);
    ASSERT_GT(cv::countNonZero(ref.mask), 100) << "the object should be in view";
    EXPECT_GE(test::mask_iou(im.mask, ref.mask), min_iou);
    // The nearest surface wins, as in the reference (this catches a cull that drops the wrong
    // side of a closed mesh, which the silhouette alone cannot): depth agrees where both see the
    // object, except on a thin fringe of ties and silhouette pixels.
    {
      int both = 0, agree = 0;
      for (int y = 0; y < ref.depth.rows; ++y)
        for (int x = 0; x < ref.depth.cols; ++x) {
          const float r = ref.depth.at<float>(y, x), d = im.depth.at<float>(y, x);
          if (r <= 0.0f || d <= 0.0f) continue;
          ++both;
          agree += std::abs(d - r) <= 1e-3f * r;
        }
      ASSERT_GT(both, 0);
      EXPECT_GE(static_cast<double>(agree) / both, 0.98) << agree << " of " << both << " depths agree";
    }

    // Lifting: 1000 random foreground pixels rebuilt from triangle id + barycentrics.
    std::vector<cv::Point> fg;
    cv::findNonZero(im.mask, fg);
    ASSERT_FALSE(fg.empty());
    std::uniform_int_distribution<size_t> pick(0, fg.size() - 1);
    int far_off = 0, off_triangle = 0, bad_depth = 0;
    double worst = 0;
    for (int k = 0; k < 1000; ++k) {
      const cv::Point p = fg[pick(rng)];
      asset::SurfacePoint sp;
      ASSERT_TRUE(im.surface_point(p.x, p.y, &sp));
      ASSERT_LT(sp.triangle, indices.size() / 3);
      if (sp.b1 < -1e-6f || sp.b2 < -1e-6f || sp.b1 + sp.b2 > 1.0f + 1e-6f) ++off_triangle;
      const Eigen::Vector3f& a = world[indices[3 * sp.triangle]];
      const Eigen::Vector3f& b = world[indices[3 * sp.triangle + 1]];
      const Eigen::Vector3f& c = world[indices[3 * sp.triangle + 2]];
      const Eigen::Vector3f q = (1.0f - sp.b1 - sp.b2) * a + sp.b1 * b + sp.b2 * c;
      const double err = (cams[v].project(q) - Eigen::Vector2f(p.x + 0.5f, p.y + 0.5f)).norm();
      worst = std::max(worst, err);
      if (err > 0.5) ++far_off;
      const float d = im.depth.at<float>(p.y, p.x);
      if (std::abs(d - cams[v].depth(q)) > 1e-4f * cams[v].depth(q)) ++bad_depth;
    }
    EXPECT_EQ(far_off, 0) << "worst reprojection error " << worst << " px";
    EXPECT_EQ(off_triangle, 0);
    EXPECT_EQ(bad_depth, 0);
  }
}

TEST(Renderer, ReportsItsDevice) {
  const render::RendererInfo info = shared_renderer().info();
  EXPECT_FALSE(info.device_name.empty());
  EXPECT_GE(info.max_image_size, 512);
  EXPECT_FALSE(Renderer::list_devices().empty());
}

TEST(Renderer, UnknownDeviceIsAClearError) {
  render::RendererConfig config;
  config.device = "no-such-gpu-xyz";
  test::expect_invalid_argument("no-such-gpu-xyz", [&] { Renderer::create(config); });
}

TEST(Renderer, BentCylinderMatchesCpuSkinningAndReference) {
  asset::Asset a = test::make_bendy_cylinder();
  const Framing f = rest_framing(a);
  asset::Pose pose = asset::rest_pose(a.tree);
  pose.local[1].rotation = Eigen::AngleAxisf(0.8f, Eigen::Vector3f::UnitZ());
  const std::vector<Camera> cams = test_views(160);
  const auto views = shared_renderer().render(a, pose, f, cams);
  ASSERT_EQ(views.size(), cams.size());
  check_views(views, cams, framed_vertices(a, pose, f), a.mesh.indices, 0.995, "cylinder");
}

TEST(Renderer, BackgroundAndUnlitColourAreExact) {
  asset::Asset a = test::make_bendy_cylinder();
  a.mesh.colors.clear();  // factor only
  const Framing f = rest_framing(a);
  render::RenderOptions opt;
  opt.background = {0.2f, 0.4f, 0.6f, 1.0f};
  opt.lighting = false;
  const auto views = shared_renderer().render(a, asset::rest_pose(a.tree), f, test_views(96), opt);
  auto srgb = [](float c) { return c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1 / 2.4f) - 0.055f; };
  const cv::Vec4b fg(cv::saturate_cast<uint8_t>(255 * srgb(0.9f)), cv::saturate_cast<uint8_t>(255 * srgb(0.6f)),
                     cv::saturate_cast<uint8_t>(255 * srgb(0.3f)), 255);
  const cv::Vec4b bg(51, 102, 153, 255);
  for (const ViewImages& v : views) {
    int wrong = 0;
    for (int y = 0; y < v.color.rows; ++y)
      for (int x = 0; x < v.color.cols; ++x) {
        const cv::Vec4b c = v.color.at<cv::Vec4b>(y, x);
        const cv::Vec4b want = v.mask.at<uint8_t>(y, x) ? fg : bg;
        for (int k = 0; k < 4; ++k) wrong += std::abs(c[k] - want[k]) > 1;
        if (!v.mask.at<uint8_t>(y, x)) {
          wrong += v.triangle.at<int32_t>(y, x) != -1;
          wrong += v.depth.at<float>(y, x) != 0.0f;
        }
      }
    EXPECT_EQ(wrong, 0);
  }
}

TEST(Renderer, DefaultBackgroundIsWhite) {
  asset::Asset a = test::make_bendy_cylinder(4, 8);
  const auto views = shared_renderer().render(a, asset::rest_pose(a.tree), rest_framing(a), test_views(32));
  EXPECT_EQ(views[0].color.at<cv::Vec4b>(0, 0), cv::Vec4b(255, 255, 255, 255));
}

TEST(Renderer, SelectedBuffersOnly) {
  asset::Asset a = test::make_bendy_cylinder(4, 8);
  render::RenderOptions opt;
  opt.buffers = render::kDepth;
  const auto views = shared_renderer().render(a, asset::rest_pose(a.tree), rest_framing(a), test_views(32), opt);
  EXPECT_TRUE(views[0].color.empty());
  EXPECT_TRUE(views[0].triangle.empty());
  EXPECT_FALSE(views[0].depth.empty());
  EXPECT_GT(cv::countNonZero(views[0].mask), 10);
}

TEST(Renderer, CachesUploadsAndIsSafeAcrossThreads) {
  render::RendererConfig config;
  config.max_image_size = 256;
  auto r = Renderer::create(config);
  asset::Asset a = test::make_bendy_cylinder();
  asset::Asset b = test::subdivide(a);  // same content hash, different mesh: must not alias
  const Framing f = rest_framing(a);
  const std::vector<Camera> cams = test_views(64);
  const auto ra = r->render(a, asset::rest_pose(a.tree), f, cams);
  r->render(a, asset::rest_pose(a.tree), f, cams);
  EXPECT_EQ(r->cached_meshes(), 1u);
  const auto rb = r->render(b, asset::rest_pose(b.tree), f, cams);
  EXPECT_EQ(r->cached_meshes(), 2u);
  EXPECT_GT(r->cached_bytes(), 0u);
  // Triangle ids of the subdivided mesh go beyond the coarse mesh's.
  double max_b = 0;
  cv::minMaxLoc(rb[0].triangle, nullptr, &max_b);
  EXPECT_GE(max_b, static_cast<double>(a.mesh.triangle_count()));

  std::vector<std::vector<ViewImages>> results(4);
  std::vector<std::thread> threads;
  for (int i = 0; i < 4; ++i)
    threads.emplace_back([&, i] { results[i] = r->render(i % 2 ? b : a, asset::rest_pose(a.tree), f, cams); });
  for (auto& t : threads) t.join();
  for (int i = 0; i < 4; ++i)
    for (size_t v = 0; v < cams.size(); ++v) {
      const auto& want = i % 2 ? rb[v] : ra[v];
      EXPECT_EQ(cv::norm(results[i][v].triangle, want.triangle, cv::NORM_INF), 0.0);
      EXPECT_EQ(cv::norm(results[i][v].color, want.color, cv::NORM_INF), 0.0);
    }
}

// Geometry goes up once; a new pose only changes the joint matrices the vertex stage skins with.
TEST(Renderer, PosesRenderWithoutReupload) {
  render::RendererConfig config;
  config.max_image_size = 128;
  auto r = Renderer::create(config);
  asset::Asset a = test::make_bendy_cylinder();
  const Framing f = rest_framing(a);
  const std::vector<Camera> cams = render::reference_views(4, 96);
  const asset::Pose rest = asset::rest_pose(a.tree);
  asset::Pose bent = rest;
  bent.local[1].rotation = Eigen::AngleAxisf(1.0f, Eigen::Vector3f::UnitZ());
  const auto first = r->render(a, rest, f, cams);
  EXPECT_GT(r->last_stats().upload_ms, 0.0);
  const auto posed = r->render(a, bent, f, cams);
  EXPECT_EQ(r->last_stats().upload_ms, 0.0);
  const auto again = r->render(a, rest, f, cams);
  EXPECT_EQ(r->last_stats().upload_ms, 0.0);
  EXPECT_EQ(r->cached_meshes(), 1u);
  check_views(posed, cams, framed_vertices(a, bent, f), a.mesh.indices, 0.995, "bent");
  for (size_t v = 0; v < cams.size(); ++v) {
    EXPECT_LT(test::mask_iou(first[v].mask, posed[v].mask), 0.98) << "the pose must show";
    EXPECT_EQ(cv::norm(first[v].triangle, again[v].triangle, cv::NORM_INF), 0.0);
  }
}

TEST(Renderer, ManyViewsSplitIntoBatchesRenderLikeOne) {
  asset::Asset a = test::make_bendy_cylinder();
  const Framing f = rest_framing(a);
  render::RendererConfig config;
  config.max_image_size = 128;
  config.max_atlas_size = 300;  // 2 × 2 views per batch: 40 views are 10 batches
  auto r = Renderer::create(config);
  render::OrbitSpec spec;
  for (int i = 0; i < 40; ++i) spec.azimuths_deg.push_back(9.0f * i);
  spec.width = spec.height = 128;
  spec.elevation_deg = 10.0f;
  const auto cams = render::orbit_cameras(spec);
  const auto all = r->render(a, asset::rest_pose(a.tree), f, cams);
  for (size_t v : {0u, 17u, 39u}) {
    const auto one = r->render(a, asset::rest_pose(a.tree), f, {cams[v]});
    // The same view drawn at another atlas position may break a tie differently where a pixel
    // centre lies exactly on a shared edge (fixed-point snapping of the offset coordinates).
    const int differ = cv::countNonZero(one[0].triangle != all[v].triangle);
    EXPECT_LE(differ, 16) << "view " << v;
    EXPECT_GE(test::mask_iou(one[0].mask, all[v].mask), 0.999) << "view " << v;
  }
}

TEST(Renderer, BadInputIsAClearError) {
  Renderer& r = shared_renderer();
  asset::Asset a = test::make_bendy_cylinder(4, 8);
  const asset::Pose pose = asset::rest_pose(a.tree);
  const Framing f = rest_framing(a);
  const std::vector<Camera> good = test_views(32);
  test::expect_invalid_argument("no views", [&] { r.render(a, pose, f, {}); });
  std::vector<Camera> zero = good;
  zero[1].width = 0;
  test::expect_invalid_argument("image size", [&] { r.render(a, pose, f, zero); });
  std::vector<Camera> huge = good;
  for (auto& c : huge) c.width = c.height = 100000;
  test::expect_invalid_argument("image size", [&] { r.render(a, pose, f, huge); });
  std::vector<Camera> nan = good;
  nan[2].world_to_camera(0, 3) = std::numeric_limits<float>::quiet_NaN();
  test::expect_invalid_argument("non-finite camera", [&] { r.render(a, pose, f, nan); });
  std::vector<Camera> fov = good;
  fov[0].fov_y_deg = std::numeric_limits<float>::infinity();
  test::expect_invalid_argument("field of view", [&] { r.render(a, pose, f, fov); });
  std::vector<Camera> mixed = good;
  mixed[3].width = 40;
  test::expect_invalid_argument("share one size", [&] { r.render(a, pose, f, mixed); });
  std::vector<Camera> many(65, good[0]);
  test::expect_invalid_argument("limit", [&] { r.render(a, pose, f, many); });

  asset::Asset empty = a;
  empty.content_hash = "empty";
  empty.mesh.indices.clear();
  test::expect_invalid_argument("empty", [&] { r.render(empty, pose, f, good); });
  asset::Asset bad_index = a;
  bad_index.content_hash = "bad-index";
  bad_index.mesh.indices[5] = 99999;
  test::expect_invalid_argument("out of range", [&] { r.render(bad_index, pose, f, good); });
  asset::Pose short_pose = pose;
  short_pose.local.pop_back();
  test::expect_invalid_argument("pose", [&] { r.render(a, short_pose, f, good); });
  Framing nan_framing = f;
  nan_framing.scale = std::numeric_limits<float>::quiet_NaN();
  test::expect_invalid_argument("framing", [&] { r.render(a, pose, nan_framing, good); });
  // Nothing above may have broken the renderer.
  EXPECT_EQ(r.render(a, pose, f, good).size(), good.size());
}

TEST(RendererAssets, SilhouettesAndLiftingMatchTheReference) {
  for (const char* rel : kAssets) {
    const asset::Asset a = load(rel);
    const Framing f = rest_framing(a);
    const asset::Pose pose = asset::rest_pose(a.tree);
    const std::vector<Camera> cams = test_views(192);
    const auto views = shared_renderer().render(a, pose, f, cams);
    check_views(views, cams, framed_vertices(a, pose, f), a.mesh.indices, 0.995, rel);
  }
}

TEST(RendererAssets, AnimationFramesMatchCpuSkinning) {
  int clips_tested = 0;
  for (const char* rel : kAssets) {
    const asset::Asset a = load(rel);
    if (a.clips.empty()) continue;
    const Framing f = rest_framing(a);
    const std::vector<Camera> cams = render::reference_views(8, 128);
    const asset::AnimationClip& clip = a.clips.front();
    for (float frac : {0.3f, 0.7f}) {
      const asset::Pose pose = asset::sample_clip(a, clip, clip.start + frac * clip.duration());
      const auto views = shared_renderer().render(a, pose, f, cams);
      check_views(views, cams, framed_vertices(a, pose, f), a.mesh.indices, 0.99,
                  std::string(rel) + " clip " + clip.name);
    }
    ++clips_tested;
  }
  EXPECT_GE(clips_tested, 2);
}

// Small triangles are rasterised by the host, the rest by the device (RendererConfig::
// host_small_triangle_centres): every split, from all on the device to all on the host, must
// give the reference's images.
TEST(RendererAssets, EverySmallTriangleSplitMatchesTheReference) {
  for (const char* rel : {"khronos/Fox.glb", "khronos/CesiumMan.glb"}) {
    const asset::Asset a = load(rel);
    const Framing f = rest_framing(a);
    const asset::Pose pose = asset::rest_pose(a.tree);
    const std::vector<Camera> cams = test_views(160);
    for (int centres : {0, 1, 16, 1 << 20}) {
      render::RendererConfig config;
      config.host_small_triangle_centres = centres;
      auto r = Renderer::create(config);
      const auto views = r->render(a, pose, f, cams);
      const render::RenderStats st = r->last_stats();
      if (centres == 0) EXPECT_GT(st.drawn_triangles, 0u);
      if (centres == 1 << 20) EXPECT_EQ(st.drawn_triangles, 0u) << "nothing left for the device";
      check_views(views, cams, framed_vertices(a, pose, f), a.mesh.indices, 0.995,
                  std::string(rel) + " centres " + std::to_string(centres));
    }
  }
}

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  const size_t row = a.cols * a.elemSize();
  for (int y = 0; y < a.rows; ++y)
    if (std::memcmp(a.ptr(y), b.ptr(y), row) != 0) return false;
  return true;
}

void expect_identical(const std::vector<ViewImages>& a, const std::vector<ViewImages>& b, const std::string& what) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t v = 0; v < a.size(); ++v) {
    SCOPED_TRACE(what + " view " + std::to_string(v));
    EXPECT_TRUE(same_pixels(a[v].color, b[v].color));
    EXPECT_TRUE(same_pixels(a[v].depth, b[v].depth));
    EXPECT_TRUE(same_pixels(a[v].mask, b[v].mask));
    EXPECT_TRUE(same_pixels(a[v].triangle, b[v].triangle));
    EXPECT_TRUE(same_pixels(a[v].barycentric, b[v].barycentric));
  }
}

// Pixels where two images of one buffer differ (sizes and types must agree).
int differing_pixels(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return a.rows * a.cols + 1;
  int count = 0;
  const size_t px = a.elemSize();
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x) count += std::memcmp(a.ptr(y) + x * px, b.ptr(y) + x * px, px) != 0;
  return count;
}

// The host rasterises small triangles with lavapipe's own coverage rule (triangle_cull.h
// SmallTriangleTarget: 1/256 px snapping shared with the device, top-left rule in integers), so
// which triangles the host takes must not change the silhouette, nor which triangles cover a
// pixel. What can still differ is which of two overlapping triangles is in front where their
// depths are nearly equal (two faces of an open sheet folding at a shared edge, or touching
// parts): lavapipe's depth buffer evaluates each triangle's depth plane in float from the
// framebuffer origin (≈1e-3 relative error on steep triangles), while the host decides such
// near-ties by the exact ray–triangle depth the resolve uses. So: masks identical; where the
// triangle ids differ the two depths are within 1e-3 of each other, the split names the nearer
// triangle along the pixel's ray (on an exact tie the earlier), and such pixels are rare; where
// the ids agree every buffer agrees bit for bit (the resolve rebuilds them from the triangle).
// Closed meshes (back faces culled, so no folds) must agree exactly.
TEST(RendererAssets, HostAndDeviceRasteriseTheSamePixels) {
  ASSERT_NE(shared_renderer().info().driver.find("llvmpipe"), std::string::npos)
      << "the contract is lavapipe's rule; this device is " << shared_renderer().info().driver;
  struct Scene {
    std::string name;
    asset::Asset asset;
    bool closed;
  };
  std::vector<Scene> scenes;
  scenes.push_back({"Fox", load("khronos/Fox.glb"), true});
  scenes.push_back({"CesiumMan", load("khronos/CesiumMan.glb"), true});
  scenes.push_back({"Alpaca", load("quaternius/Alpaca.glb"), false});
  scenes.push_back({"sample", asset::make_sample_asset(), false});
  // Fine enough that nearly every triangle is small (as at the benchmark's 131k triangles).
  scenes.push_back({"Alpaca subdivided twice", test::subdivide(test::subdivide(load("quaternius/Alpaca.glb"))), false});
  const std::vector<int> thresholds = {0, 16, 64, 1 << 20};
  std::vector<std::unique_ptr<Renderer>> renderers;
  for (int centres : thresholds) {
    render::RendererConfig config;
    config.host_small_triangle_centres = centres;
    renderers.push_back(Renderer::create(config));
  }
  const std::vector<Camera> cams = test_views(256);
  size_t host_triangles = 0;
  for (const Scene& scene : scenes) {
    const asset::Asset& a = scene.asset;
    std::vector<std::pair<std::string, asset::Pose>> poses = {{"rest", asset::rest_pose(a.tree)}};
    if (!a.clips.empty()) {
      const asset::AnimationClip& clip = a.clips.front();
      poses.push_back({clip.name + " at 0.4", asset::sample_clip(a, clip, clip.start + 0.4f * clip.duration())});
    }
    const Framing f = rest_framing(a);
    for (const auto& [pose_name, pose] : poses) {
      const auto device_only = renderers[0]->render(a, pose, f, cams);
      const size_t device_drawn = renderers[0]->last_stats().drawn_triangles;
      for (size_t r = 1; r < renderers.size(); ++r) {
        const auto split = renderers[r]->render(a, pose, f, cams);
        host_triangles += device_drawn - renderers[r]->last_stats().drawn_triangles;
        const std::string what = scene.name + " " + pose_name + ", " + std::to_string(thresholds[r]) + " centres";
        int foreground = 0, differing = 0;
        for (size_t v = 0; v < cams.size(); ++v) {
          SCOPED_TRACE(what + ", view " + std::to_string(v));
          const ViewImages &d = device_only[v], &s = split[v];
          EXPECT_EQ(differing_pixels(s.mask, d.mask), 0);
          foreground += cv::countNonZero(d.mask);
          for (int y = 0; y < d.mask.rows; ++y)
            for (int x = 0; x < d.mask.cols; ++x) {
              const int td = d.triangle.at<int32_t>(y, x), ts = s.triangle.at<int32_t>(y, x);
              if (td == ts) {
                EXPECT_EQ(std::memcmp(&s.barycentric.at<cv::Vec2f>(y, x), &d.barycentric.at<cv::Vec2f>(y, x), 8), 0);
                EXPECT_EQ(std::memcmp(&s.depth.at<float>(y, x), &d.depth.at<float>(y, x), 4), 0);
                EXPECT_EQ(s.color.at<cv::Vec4b>(y, x), d.color.at<cv::Vec4b>(y, x));
                continue;
              }
              ++differing;
              const float zd = d.depth.at<float>(y, x), zs = s.depth.at<float>(y, x);
              EXPECT_LE(std::abs(zs - zd), 1e-3f * zd) << "not a near-tie at " << x << "," << y;
              EXPECT_TRUE(zs < zd || (zs == zd && ts < td))
                  << "at " << x << "," << y << " the split names triangle " << ts << " at depth " << zs
                  << ", the device triangle " << td << " at the nearer " << zd;
            }
        }
        std::printf("%s: %d of %d foreground pixels name another triangle\n", what.c_str(), differing, foreground);
        if (scene.closed) EXPECT_EQ(differing, 0) << what;
        EXPECT_LE(differing, foreground / 2000) << what;
      }
    }
  }
  EXPECT_GT(host_triangles, 100000u) << "the host must have taken over many triangles";
}

// The default (host_small_triangle_centres < 0) hands small triangles to the host on lavapipe,
// and that changes no pixel of a closed mesh.
TEST(Renderer, DefaultLetsTheHostRasteriseSmallTrianglesOnLavapipe) {
  ASSERT_NE(shared_renderer().info().driver.find("llvmpipe"), std::string::npos);
  const asset::Asset a = load("khronos/CesiumMan.glb");
  const Framing f = rest_framing(a);
  const std::vector<Camera> cams = render::reference_views(4, 128);
  render::RendererConfig device_only;
  device_only.host_small_triangle_centres = 0;
  auto split = Renderer::create({});
  auto all_device = Renderer::create(device_only);
  const auto s = split->render(a, asset::rest_pose(a.tree), f, cams);
  const auto d = all_device->render(a, asset::rest_pose(a.tree), f, cams);
  EXPECT_LT(split->last_stats().drawn_triangles * 4, all_device->last_stats().drawn_triangles);
  expect_identical(s, d, "default vs device only");
}

// The host stages split views over ThreadSettings::render threads; neither the thread count
// nor what was rendered before may change a single pixel.
TEST(Renderer, ThreadCountAndCallHistoryDoNotChangeAPixel) {
  const asset::Asset a = load("khronos/CesiumMan.glb");
  const asset::Asset other = load("khronos/Fox.glb");
  const Framing f = rest_framing(a);
  const asset::AnimationClip& clip = a.clips.front();
  const asset::Pose pose = asset::sample_clip(a, clip, clip.start + 0.4f * clip.duration());
  const std::vector<Camera> cams = test_views(200);
  render::RendererConfig one, two;
  one.threads.render = 1;
  two.threads.render = 2;
  auto r1 = Renderer::create(one);
  auto r2 = Renderer::create(two);
  const auto first = r1->render(a, pose, f, cams);
  expect_identical(first, r2->render(a, pose, f, cams), "1 vs 2 threads");
  // Another asset, another pose and other views in between, then the same request again.
  r2->render(other, asset::rest_pose(other.tree), rest_framing(other), test_views(96));
  r2->render(a, asset::rest_pose(a.tree), f, render::reference_views(4, 256));
  expect_identical(first, r2->render(a, pose, f, cams), "after other renders");
}

}  // namespace
}  // namespace a3d
