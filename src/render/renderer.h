// Headless Vulkan rasteriser: all views of one request in one submission, skinned on the device.
//
// Per view it returns colour, linear camera depth, a foreground mask and the surface buffers
// (triangle id + barycentrics) that lift any foreground pixel to a point on the mesh. Pixels
// follow camera.h (pixel (i, j) is sampled at its centre (i + 0.5, j + 0.5), rows downwards).
//
// Device: Mesa lavapipe (llvmpipe, CPU) by default, any Vulkan 1.1 device by name or index.
// Geometry is uploaded once per asset (cache keyed by Asset::content_hash, bounded in bytes) and
// every pose after that only uploads joint matrices. The device skins in the vertex stage (once
// per pose, bind-space vertices as attributes, joint matrices in a uniform buffer) and rasterises
// triangle ids of all views into one atlas; the host culls before that pass, rasterising the
// small triangles itself (RendererConfig::host_small_triangle_centres), and resolves ids into
// the buffers (see host_resolve.h for why). Results depend only on the request: not on the
// thread count nor on earlier calls. Safe to call from several threads at once
// (calls are serialised on the one device queue; lavapipe itself uses ThreadSettings::render
// threads).
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "asset/model.h"
#include "asset/pose.h"
#include "core/threads.h"
#include "render/camera.h"

namespace a3d::render {

struct RendererConfig {
  // "" picks lavapipe (llvmpipe) when present, else the first device. Otherwise a device index
  // ("0", "1", ...) or a case-insensitive substring of the device name ("llvmpipe", "NVIDIA").
  std::string device;
  ThreadSettings threads;                  // threads.render → LP_NUM_THREADS (before the instance)
  size_t mesh_cache_bytes = size_t{1} << 30;  // uploaded meshes kept, least recently used evicted
  int max_image_size = 4096;               // per view, width and height
  int max_views = 64;                      // per request
  // Side of the id/depth atlas all views of a batch are drawn into (clamped to the device limit);
  // more views than fit render as several batches within the same submission.
  int max_atlas_size = 8192;
  size_t max_total_pixels = size_t{1} << 25;  // per request, all views (bounds the read-back)
  // Triangles whose bounding box holds at most this many pixel centres are rasterised by the
  // host during the cull instead of by the device (0: the device draws every survivor; < 0,
  // the default: 16 on lavapipe, 0 on any other device, GPUs included). lavapipe's front end costs
  // ~200 ns per triangle per view whatever the triangle's size, so on fine meshes nearly all of
  // its work was triangles covering a few pixels: 16 is 2.5–3× faster there
  // (benchmarks/render/REPORT.md). The host decides coverage with lavapipe's own rule (see
  // triangle_cull.h SmallTriangleTarget), so on lavapipe the threshold changes no silhouette
  // pixel and no pixel's set of covering triangles; only where two overlapping triangles are
  // within 1e-3 in depth may another of the two be named (≈1 pixel in 10^4 on open meshes, none
  // on closed ones), the host's being the nearer along the pixel's ray. On another device the
  // host's rule is still Vulkan's, but that device's snapping and depth precision are its own.
  int host_small_triangle_centres = -1;
  // Process-wide malloc tuning (trim threshold 1 GiB, mmap threshold 32 MiB): lavapipe allocates
  // and frees its binning memory on every flush, and with glibc's defaults those pages go back
  // to the kernel and fault in again each frame, which cost 3-4x the rasterisation itself here.
  bool tune_malloc = true;
};

// Which buffers to read back; the mask is always produced.
enum RenderBuffer : unsigned {
  kColor = 1u << 0,
  kDepth = 1u << 1,
  kSurface = 1u << 2,  // triangle id + barycentrics
  kAllBuffers = kColor | kDepth | kSurface,
};

struct RenderOptions {
  // Display (sRGB-encoded) RGBA in [0, 1]. White (docs/cameras.md, "Backgrounds and shading").
  Eigen::Vector4f background{1.0f, 1.0f, 1.0f, 1.0f};
  // Simple two-sided headlight: albedo · (ambient + (1 − ambient)·|n·v|). Off = pure albedo
  // (what the reference solve renders, docs/cameras.md "Backgrounds and shading").
  bool lighting = true;
  float ambient = 0.55f;
  unsigned buffers = kAllBuffers;
};

struct ViewImages {
  cv::Mat color;        // CV_8UC4 RGBA (sRGB), background = RenderOptions::background
  cv::Mat depth;        // CV_32FC1 linear camera depth (−z_camera, world units after Framing); 0 = background
  cv::Mat mask;         // CV_8UC1, 255 = foreground
  cv::Mat triangle;     // CV_32SC1 index into SkinnedMesh triangles (indices[3t..3t+2]); −1 = background
  cv::Mat barycentric;  // CV_32FC2 (b1, b2) as in asset::SurfacePoint; 0 on background

  // The mesh point under pixel (x, y); false on background or outside the image.
  bool surface_point(int x, int y, asset::SurfacePoint* out) const;
};

// Where the time of the most recent render call went (milliseconds).
struct RenderStats {
  double upload_ms = 0;    // mesh upload (0 on a cache hit)
  double prepare_ms = 0;   // validation, joint/camera upload, command recording
  double skin_ms = 0;      // skinning submission (vertex-stage pass), submit → fence
  double cull_ms = 0;      // host: per-view culling of triangles that cannot cover a pixel centre
  double device_ms = 0;    // visibility submission, submit → fence; of which (device timestamps):
  double raster_ms = 0;    //   visibility passes of all views,
  double transfer_ms = 0;  //   copies of the triangle-id tiles to host memory
  double resolve_ms = 0;   // host: barycentrics, depth, shading into the returned images
  size_t triangles = 0, views = 0;
  size_t drawn_triangles = 0;  // summed over views, after culling, handed to the device
};

struct RendererInfo {
  std::string device_name;
  std::string driver;  // e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  bool is_cpu = false;
  int max_image_size = 0;
  int max_views = 0;
};

class Renderer {
 public:
  // Creates the Vulkan instance (no window-system extensions) and device, compiles the embedded
  // pipelines. Throws a3d::Error kUnavailable when there is no Vulkan loader or device, and
  // kInvalidArgument (naming the devices present) when `config.device` matches none.
  static std::unique_ptr<Renderer> create(const RendererConfig& config = {});
  // Names of the Vulkan devices present ("" list when Vulkan is unavailable); never throws.
  static std::vector<std::string> list_devices();

  virtual ~Renderer() = default;
  virtual RendererInfo info() const = 0;

  // Renders `asset` under `pose` (CPU forward kinematics, device skinning) seen through
  // `framing` (world → the unit cube the cameras look at) from every camera.
  // Throws kInvalidArgument for zero/too many views, an image size of 0 or above the limit, a
  // non-finite camera, an empty or inconsistent mesh, or a pose that does not fit the asset.
  virtual std::vector<ViewImages> render(const asset::Asset& asset, const asset::Pose& pose,
                                         const Framing& framing, const std::vector<Camera>& cameras,
                                         const RenderOptions& options = {}) = 0;
  // Same with the per-joint skinning matrices (asset::skinning_matrices: jointGlobal ×
  // inverseBind) given directly, e.g. by a solver that parametrises joints itself.
  virtual std::vector<ViewImages> render_skinned(const asset::Asset& asset,
                                                 const asset::Matrices& skinning,
                                                 const Framing& framing,
                                                 const std::vector<Camera>& cameras,
                                                 const RenderOptions& options = {}) = 0;

  virtual RenderStats last_stats() const = 0;

  // Number of meshes and bytes currently in the upload cache.
  virtual size_t cached_meshes() const = 0;
  virtual size_t cached_bytes() const = 0;
};

}  // namespace a3d::render
