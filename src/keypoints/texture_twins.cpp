#include "keypoints/texture_twins.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "keypoints/lifting.h"

namespace a3d::keypoints {
namespace {

Eigen::Vector2f texcoord_of(const SourceGeometry& g, const asset::SurfacePoint& s) {
  const uint32_t* t = &g.indices[3 * s.triangle];
  return (1.0f - s.b1 - s.b2) * g.texcoords[t[0]] + s.b1 * g.texcoords[t[1]] + s.b2 * g.texcoords[t[2]];
}

// Twice the signed texture-space area of triangle t.
float texture_area2(const SourceGeometry& g, uint32_t t) {
  const Eigen::Vector2f a = g.texcoords[g.indices[3 * t]], b = g.texcoords[g.indices[3 * t + 1]],
                        c = g.texcoords[g.indices[3 * t + 2]];
  const Eigen::Vector2f ab = b - a, ac = c - a;
  return ab.x() * ac.y() - ab.y() * ac.x();
}

}  // namespace

TextureTwins::TextureTwins(const SourceGeometry& geometry, float min_separation)
    : geometry_(geometry), min_separation_(min_separation) {
  if (!(min_separation > 0)) invalid_argument("texture twins: min separation {} must be > 0", min_separation);
  const size_t triangles = geometry.indices.size() / 3;
  if (geometry.texcoords.empty() && geometry.triangle_texture.empty()) return;
  if (geometry.texcoords.size() != geometry.vertices.size() || geometry.triangle_texture.size() != triangles)
    invalid_argument("texture twins: {} texture coordinates for {} vertices and {} triangle textures for {} triangles",
                     geometry.texcoords.size(), geometry.vertices.size(), geometry.triangle_texture.size(), triangles);
  Eigen::Vector2f lo(INFINITY, INFINITY), hi(-INFINITY, -INFINITY);
  std::vector<uint32_t> textured;
  std::vector<Eigen::Vector4f> boxes;  // texture-space bounds per textured triangle: lo x, lo y, hi x, hi y
  for (uint32_t t = 0; t < triangles; ++t) {
    if (geometry.triangle_texture[t] < 0) continue;
    for (int k = 0; k < 3; ++k) {
      const uint32_t i = geometry.indices[3 * t + k];
      if (i >= geometry.texcoords.size())
        invalid_argument("texture twins: triangle {} indexes vertex {} of {}", t, i, geometry.texcoords.size());
      if (!geometry.texcoords[i].allFinite())
        invalid_argument("texture twins: triangle {} has a non-finite texture coordinate", t);
    }
    if (!(std::abs(texture_area2(geometry, t)) > 1e-12f)) continue;
    Eigen::Vector2f a(INFINITY, INFINITY), b(-INFINITY, -INFINITY);
    for (int k = 0; k < 3; ++k) {
      a = a.cwiseMin(geometry.texcoords[geometry.indices[3 * t + k]]);
      b = b.cwiseMax(geometry.texcoords[geometry.indices[3 * t + k]]);
    }
    textured.push_back(t);
    boxes.emplace_back(a.x(), a.y(), b.x(), b.y());
    lo = lo.cwiseMin(a);
    hi = hi.cwiseMax(b);
  }
  textured_triangles_ = textured.size();
  if (textured.empty()) return;
  // About one triangle per cell on an evenly filled atlas; coarser where triangles span much of
  // it (a tiled texture: every quad on the whole atlas), so the index stays within a few entries
  // per triangle instead of growing with the square of the triangle count.
  origin_ = lo;
  constexpr double kMaxEntriesPerTriangle = 8;
  for (cells_ = std::clamp(static_cast<int>(std::sqrt(static_cast<double>(textured.size()))), 1, 1024);;
       cells_ /= 2) {
    cell_size_ = std::max((hi - lo).maxCoeff() / static_cast<float>(cells_), 1e-9f);
    double entries = 0;
    for (const Eigen::Vector4f& box : boxes)
      entries += double(cell_of(box[2], 0) - cell_of(box[0], 0) + 1) *
                 double(cell_of(box[3], 1) - cell_of(box[1], 1) + 1);
    if (cells_ == 1 || entries <= kMaxEntriesPerTriangle * static_cast<double>(boxes.size())) break;
  }
  cell_triangles_.assign(static_cast<size_t>(cells_) * cells_, {});
  for (size_t i = 0; i < textured.size(); ++i) {
    const Eigen::Vector4f& box = boxes[i];
    for (int y = cell_of(box[1], 1); y <= cell_of(box[3], 1); ++y)
      for (int x = cell_of(box[0], 0); x <= cell_of(box[2], 0); ++x)
        cell_triangles_[y * cells_ + x].push_back(textured[i]);
  }
}

int TextureTwins::cell_of(float value, int axis) const {
  return std::clamp(static_cast<int>(std::floor((value - origin_[axis]) / cell_size_)), 0, cells_ - 1);
}

TextureTwins::Twins TextureTwins::twins_of(const asset::SurfacePoint& point) const {
  Twins out;
  const size_t triangles = geometry_.indices.size() / 3;
  if (empty() || point.triangle >= triangles || geometry_.triangle_texture[point.triangle] < 0) return out;
  const int texture = geometry_.triangle_texture[point.triangle];
  const Eigen::Vector2f u = texcoord_of(geometry_, point);
  const Eigen::Vector3f here = surface_position(geometry_, point);
  std::vector<Eigen::Vector3f> places{here};
  constexpr float kInside = 1e-4f;  // barycentric slack: a texel on a shared UV edge belongs to both
  for (uint32_t t : cell_triangles_[cell_of(u.y(), 1) * cells_ + cell_of(u.x(), 0)]) {
    if (geometry_.triangle_texture[t] != texture) continue;
    const Eigen::Vector2f a = geometry_.texcoords[geometry_.indices[3 * t]];
    const Eigen::Vector2f ab = geometry_.texcoords[geometry_.indices[3 * t + 1]] - a,
                          ac = geometry_.texcoords[geometry_.indices[3 * t + 2]] - a, ap = u - a;
    const float det = texture_area2(geometry_, t);
    const float b1 = (ap.x() * ac.y() - ap.y() * ac.x()) / det, b2 = (ab.x() * ap.y() - ab.y() * ap.x()) / det;
    if (b1 < -kInside || b2 < -kInside || b1 + b2 > 1.0f + kInside) continue;
    const float w1 = std::clamp(b1, 0.0f, 1.0f), w2 = std::clamp(b2, 0.0f, 1.0f - w1);
    const asset::SurfacePoint twin{t, w1, w2};
    const Eigen::Vector3f there = surface_position(geometry_, twin);
    const bool same_place = std::any_of(places.begin(), places.end(), [&](const Eigen::Vector3f& p) {
      return (p - there).norm() < min_separation_;
    });
    if (same_place) continue;
    if (out.points.size() == kMaxTwins) return {{}, true};
    places.push_back(there);
    out.points.push_back(twin);
  }
  return out;
}

size_t resolve_texture_twins(std::vector<Correspondence>& pairs, const render::Camera& camera,
                             const SourceGeometry& geometry, const TextureTwins& twins,
                             const TwinResolutionOptions& o) {
  if (!(o.nearer_ratio > 0 && o.nearer_ratio <= 1))
    invalid_argument("texture twins: nearer ratio {} outside (0, 1]", o.nearer_ratio);
  if (!o.enabled || twins.empty()) return 0;
  size_t moved = 0;
  for (Correspondence& c : pairs) {
    const float own = (camera.project(surface_position(geometry, c.surface)) - c.target_px).norm();
    float best = own;
    for (const asset::SurfacePoint& twin : twins.twins_of(c.surface).points) {
      const Eigen::Vector2f at = camera.project(surface_position(geometry, twin));
      const float d = (at - c.target_px).norm();
      if (d < best && d <= o.nearer_ratio * own) {
        best = d;
        c.surface = twin;
        c.source_px = at;
      }
    }
    moved += best < own;
  }
  return moved;
}

}  // namespace a3d::keypoints
