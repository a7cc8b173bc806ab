// Per-view triangle culling on the host before the visibility pass. lavapipe's front end (vertex
// fetch, clipping, setup, binning) costs ~100 ns per triangle per view on one thread; on a large
// mesh most triangles are smaller than a pixel and cover no pixel centre, so the host drops
// those (and those outside the view) and each view draws only the survivors.
#pragma once

#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include <Eigen/Core>

namespace a3d::render {

struct CullView {
  Eigen::Matrix4f camera_from_world;
  float tan_half_x = 0, tan_half_y = 0;
  int width = 0, height = 0;
  float near_plane = 0.1f, far_plane = 1000.0f;  // camera.h's projection (device depth, clipping)
  // Per triangle +1 / −1: the outward winding of the closed part it belongs to (see
  // closed_parts), 0 for triangles on no closed part. A back face of a closed part can never be
  // the nearest surface while the camera is outside that part, so it is dropped when every vertex
  // lies beyond the near plane (then the camera cannot be inside and nothing is clipped open).
  // Null: two-sided, keep both.
  const int8_t* triangle_winding = nullptr;
};

// Small triangles rasterised by the host during the cull instead of being handed to the device:
// lavapipe's front end costs ~200 ns per triangle per view whatever the triangle's size, while a
// triangle that spans at most a few pixel centres costs the host a few edge tests.
//
// The host decides coverage exactly as lavapipe (Mesa 22.3 llvmpipe) does, so that moving a
// triangle between host and device never changes which pixels it covers (Vulkan's rules, with
// llvmpipe's choices where the spec leaves room):
// - vertices snap to 1/256 px (subPixelPrecisionBits = 8), rounding to nearest, ties to even;
//   the device receives the same snapped positions (see DeviceVertex), so both snap alike;
// - a pixel is covered when its centre is strictly inside all three edges, or on an edge that is
//   a left edge or a horizontal top edge (top-left rule, y down), decided in exact integers;
// - triangles with zero snapped area cover nothing; both windings are drawn;
// - a triangle that would be clipped (any vertex off the image, before the near plane or beyond
//   the far plane) stays with the device, whose clipper moves vertices.
// Among host triangles the nearest linear depth along the pixel's ray wins; depths within 1e-3 of
// each other are decided by the resolve's exact ray–triangle depth (ray_hit.h), ties keeping the
// earlier triangle. The resolve merges these pixels with the device's by that same rule.
// (lavapipe's depth buffer is the one thing not reproduced: it evaluates each depth plane in
// float from the framebuffer origin, so where two overlapping triangles are that close in depth
// it may name the other one; benchmarks/render/REPORT.md, session 5.)
struct SmallTriangleTarget {
  uint32_t* ids = nullptr;  // width × height: mesh triangle + 1, 0 = none (cleared by the caller)
  float* depth = nullptr;   // width × height: linear depth of ids (+inf where none)
  int max_centres = 0;      // triangles whose box holds at most this many pixel centres come here
};

// A vertex as the device's visibility pass receives it (clip space, Vulkan depth in [0, w]).
// Vertices beyond the near plane arrive already divided (w = 1) with x, y at their snapped pixel
// position, so the device's own snapping reproduces the host's exactly; others (only on
// triangles the device clips) as homogeneous clip coordinates.
struct DeviceVertex {
  float x, y, z, w;
};

// Snapped sub-pixel coordinate of a window coordinate: 256 × (v − 0.5) rounded to nearest even,
// so that the centre of pixel k is at 256·k.
int32_t snap_to_subpixel(float v);

// Scratch reused across calls so the culling itself does not page memory in every frame.
struct CullScratch {
  std::vector<float> screen;  // per vertex: window x, y (pixels), linear depth
};

// Kept mesh triangle indices of one view, and their corners as the device draws them. Grown
// without value-initialising (a std::vector resize would clear megabytes per view per frame at
// 1M triangles only to overwrite them).
class KeptTriangles {
 public:
  const uint32_t* data() const { return data_.get(); }
  // 3 per kept triangle, in the same order.
  const std::vector<DeviceVertex>& vertices() const { return vertices_; }
  std::vector<DeviceVertex>& vertices() { return vertices_; }
  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  // Room for `n` entries, contents unspecified; size() becomes 0.
  uint32_t* reset(size_t n) {
    if (n > capacity_) {
      data_.reset(new uint32_t[n]);
      capacity_ = n;
    }
    size_ = 0;
    vertices_.clear();
    return data_.get();
  }
  void set_size(size_t n) { size_ = n; }

 private:
  std::unique_ptr<uint32_t[]> data_;
  size_t capacity_ = 0, size_ = 0;
  std::vector<DeviceVertex> vertices_;
};

// Fills `kept` with the mesh indices of the triangles to draw, in mesh order, and their device
// vertices. Conservative: a triangle is dropped only if no pixel centre can be inside it (with a
// margin for the rasteriser's fixed-point snapping), it lies outside the image, or it is
// degenerate on screen; triangles reaching the near plane are always kept. Back faces of closed
// parts are dropped as described at CullView::triangle_winding.
// With `small` set, triangles whose pixel-centre box is at most small->max_centres (and that the
// device would not clip) are rasterised into it (see SmallTriangleTarget) and not kept.
void cull_triangles(const float* skinned, size_t vertex_count, const uint32_t* indices, size_t triangle_count,
                    const CullView& view, CullScratch& scratch, KeptTriangles& kept,
                    const SmallTriangleTarget* small = nullptr);

// The closed parts of a mesh: after welding by exact position, triangles joined through shared
// edges form a part; a part is closed when each of its directed edges occurs once and its
// reverse once (consistently wound, watertight). Computed once per uploaded mesh.
struct ClosedParts {
  static constexpr uint32_t kOpen = 0xffffffffu;
  std::vector<uint32_t> part_of_triangle;  // index of the triangle's closed part, kOpen if none
  uint32_t count = 0;                      // closed parts
  size_t closed_triangles = 0;             // triangles on closed parts
};
ClosedParts closed_parts(const std::vector<Eigen::Vector3f>& positions, const std::vector<uint32_t>& indices);

// For one pose: per triangle the outward winding (+1 / −1, the sign of its part's signed
// volume in the skinned vertices) of its closed part, 0 on open parts or flat parts.
void part_windings(const float* skinned, const uint32_t* indices, const ClosedParts& parts,
                   std::vector<double>& volume_scratch, std::vector<int8_t>& winding);

// Signed volume enclosed by the triangles of the skinned vertices (position vec4 + normal vec4
// each): its sign is the winding of a closed mesh in this pose, which skinning may mirror.
double signed_volume(const float* skinned, const uint32_t* indices, size_t triangle_count);

}  // namespace a3d::render
