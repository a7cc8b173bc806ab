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
  float near_plane = 0.1f;
  // +1 / −1: the mesh is closed with faces wound counter-clockwise / clockwise seen from outside,
  // so a back face can never be the nearest surface while the camera is outside the mesh; it is
  // dropped when every vertex lies beyond the near plane (then the camera cannot be inside and
  // nothing is clipped open). 0: two-sided, keep both.
  int closed_winding = 0;
  // Per triangle, the same sign for the closed part it belongs to (see closed_parts), 0 for
  // triangles on no closed part. When set it replaces closed_winding: a back face of a closed
  // part is hidden behind that part's own front faces whatever else the mesh holds.
  const int8_t* triangle_winding = nullptr;
  float far_plane = std::numeric_limits<float>::infinity();  // only for the small-triangle path
};

// Small triangles rasterised by the host during the cull instead of being handed to the device:
// lavapipe's front end costs ~200 ns per triangle per view whatever the triangle's size, while a
// triangle that spans at most a few pixel centres costs the host a few edge tests. Exact: a
// centre is covered when it is inside or on every edge (the reference's rule), the nearest
// linear depth wins and ties keep the earlier triangle, so the result depends only on the mesh
// and the view. The resolve merges these pixels with the device's by exact depth.
struct SmallTriangleTarget {
  uint32_t* ids = nullptr;  // width × height: mesh triangle + 1, 0 = none (cleared by the caller)
  float* depth = nullptr;   // width × height: linear depth of ids (+inf where none)
  int max_centres = 0;      // triangles whose box holds at most this many pixel centres come here
};

// Scratch reused across calls so the culling itself does not page memory in every frame.
struct CullScratch {
  std::vector<float> screen;  // x, y, depth per vertex
};

// Kept mesh triangle indices of one view. Grown without value-initialising (a std::vector
// resize would clear megabytes per view per frame at 1M triangles only to overwrite them).
class KeptTriangles {
 public:
  const uint32_t* data() const { return data_.get(); }
  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  // Room for `n` entries, contents unspecified; size() becomes 0.
  uint32_t* reset(size_t n) {
    if (n > capacity_) {
      data_.reset(new uint32_t[n]);
      capacity_ = n;
    }
    size_ = 0;
    return data_.get();
  }
  void set_size(size_t n) { size_ = n; }

 private:
  std::unique_ptr<uint32_t[]> data_;
  size_t capacity_ = 0, size_ = 0;
};

// Fills `kept` with the mesh indices of the triangles to draw, in mesh order. Conservative: a
// triangle is dropped only if no pixel centre can be inside it (with a margin for the
// rasteriser's fixed-point snapping), it lies outside the image, or it is degenerate on screen;
// triangles reaching the near plane are always kept. Back faces of a closed mesh are dropped
// as described at CullView::closed_winding.
// With `small` set, triangles whose pixel-centre box is at most small->max_centres (and that lie
// between the near and far planes) are rasterised into it and not kept.
void cull_triangles(const float* skinned, size_t vertex_count, const uint32_t* indices, size_t triangle_count,
                    const CullView& view, CullScratch& scratch, KeptTriangles& kept,
                    const SmallTriangleTarget* small = nullptr);

// +1 / −1 when the mesh, welded by exact vertex position, is closed and consistently wound
// with outward faces counter-clockwise / clockwise (signed volume); 0 otherwise. For
// CullView::closed_winding, computed once per uploaded mesh.
int closed_winding(const std::vector<Eigen::Vector3f>& positions, const std::vector<uint32_t>& indices);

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
