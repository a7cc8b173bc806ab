// Surfaces that share texture. Game assets often map mirrored or repeated parts (the left and the
// right wing, a row of identical tail feathers) onto one region of the texture atlas, so an
// appearance matcher finds the same texel in several places and cannot know which of the surfaces
// it saw. On the phoenix asset almost every wrong classical match was such a twin: the right texel
// on the wrong wing (benchmarks/keypoints/REPORT.md, session 7). The mesh itself says which
// surfaces share a texel; this index finds them, and `resolve_texture_twins` re-anchors a match on
// the twin that explains it with the least motion.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "asset/model.h"
#include "keypoints/correspondence.h"
#include "render/camera.h"

namespace a3d::keypoints {

class TextureTwins {
 public:
  // Indexes the textured triangles of `geometry` (which must outlive the index) in texture space.
  // Triangles whose texture coordinates have no area (a whole triangle on one texel: flat colour,
  // nothing a matcher could find) are left out. Points closer than
  // `min_separation` on the rest surface are one place (a UV seam, neighbouring triangles), not
  // twins. Repeat-wrapped coordinates (u and u + 1) are not folded together.
  explicit TextureTwins(const SourceGeometry& geometry, float min_separation = 0.05f);

  // True when nothing is textured: no point has a twin.
  bool empty() const { return textured_triangles_ == 0; }

  // A texel found in more places than this belongs to a tiling (a repeating texture), where the
  // least motion decides nothing reliably: such points are reported as tiled, not listed.
  static constexpr size_t kMaxTwins = 8;

  struct Twins {
    std::vector<asset::SurfacePoint> points;  // the other places that show the texel, one point each
    bool tiled = false;                       // more than kMaxTwins places: `points` is empty
  };
  // The other places of the surface that show the same texel as `point`.
  Twins twins_of(const asset::SurfacePoint& point) const;

 private:
  const SourceGeometry& geometry_;
  float min_separation_;
  Eigen::Vector2f origin_{0, 0};
  float cell_size_ = 1;
  int cells_ = 1;
  std::vector<std::vector<uint32_t>> cell_triangles_;  // row-major cells_ × cells_
  size_t textured_triangles_ = 0;

  int cell_of(float value, int axis) const;
};

struct TwinResolutionOptions {
  bool enabled = true;
  // A match moves to a twin only when the twin's rest-pose projection lies at most this fraction
  // of the matched surface's distance from the target point. The rule is "the least image motion
  // explains it", and it must be clear: where twins project close together (a side view of
  // mirrored parts) either is as likely and the matcher's own choice stands. 0.3 measured best on
  // the phoenix (REPORT.md); 0.5–1.0 moved correct side-view matches to the far wing.
  float nearer_ratio = 0.3f;
  float min_separation = 0.05f;  // TextureTwins' one-place distance, rest-surface units
};

// Re-anchors each correspondence of one view on the twin of its surface point whose rest-pose
// projection through `camera` (the view's camera; the target is seen through the same one) is
// clearly nearer its target point; points of a tiling stay. Updates `surface` and the diagnostic
// `source_px`; the target point and confidence stay. Returns how many moved.
size_t resolve_texture_twins(std::vector<Correspondence>& pairs, const render::Camera& camera,
                             const SourceGeometry& geometry, const TextureTwins& twins,
                             const TwinResolutionOptions& options = {});

}  // namespace a3d::keypoints
