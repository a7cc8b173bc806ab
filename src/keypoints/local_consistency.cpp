#include "keypoints/local_consistency.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>

#include <Eigen/Dense>

#include "core/error.h"

namespace a3d::keypoints {
namespace {

using Affine = LocalAffine;

// The affine map taking three source points exactly onto their targets; nothing when the source
// triangle is too thin to pin one down.
std::optional<Affine> affine_through(const MatchForVerification& a, const MatchForVerification& b,
                                     const MatchForVerification& c, float min_area_px2) {
  Eigen::Matrix2f s, t;
  s << b.source_px - a.source_px, c.source_px - a.source_px;
  t << b.target_px - a.target_px, c.target_px - a.target_px;
  const float det = s.determinant();
  if (std::abs(det) < 2.0f * min_area_px2) return std::nullopt;
  Affine m;
  m.leftCols<2>() = t * s.inverse();
  m.col(2) = a.target_px - m.leftCols<2>() * a.source_px;
  return m;
}

// Least-squares affine over the given matches (at least 3, not collinear).
std::optional<Affine> affine_least_squares(const std::vector<MatchForVerification>& m, const std::vector<int>& use) {
  Eigen::MatrixXf a(use.size(), 3);
  Eigen::MatrixXf b(use.size(), 2);
  for (size_t r = 0; r < use.size(); ++r) {
    a.row(r) << m[use[r]].source_px.transpose(), 1.0f;
    b.row(r) = m[use[r]].target_px.transpose();
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXf> qr(a);
  if (qr.rank() < 3) return std::nullopt;
  const Eigen::MatrixXf x = qr.solve(b);  // 3 × 2
  Affine out;
  out = x.transpose();
  return out;
}

// The indices of the `k` matches nearest to `where` in neighbourhood space, leaving out `exclude`.
std::vector<int> nearest_others(const std::vector<MatchForVerification>& m, const Eigen::Vector3f& where,
                                int exclude, int k) {
  std::vector<int> order;
  order.reserve(m.size());
  for (size_t j = 0; j < m.size(); ++j)
    if (static_cast<int>(j) != exclude) order.push_back(static_cast<int>(j));
  const size_t n = std::min(order.size(), static_cast<size_t>(k));
  const auto dist = [&](int j) { return (m[j].neighbourhood - where).squaredNorm(); };
  std::partial_sort(order.begin(), order.begin() + n, order.end(),
                    [&](int a, int b) { return dist(a) < dist(b) || (dist(a) == dist(b) && a < b); });
  order.resize(n);
  return order;
}

// Exhaustive RANSAC over all triples of the neighbourhood (at most C(k,3) models, deterministic):
// the affine with the most neighbours within `fit_tol`, refitted on them. Nothing when fewer than
// `min_support` neighbours agree on any model.
std::optional<Affine> local_affine(const std::vector<MatchForVerification>& m, const std::vector<int>& nb,
                                   float fit_tol, int min_support) {
  const float tol2 = fit_tol * fit_tol;
  std::vector<int> best;
  float best_error = 0;
  std::vector<int> inliers;
  for (size_t a = 0; a < nb.size(); ++a)
    for (size_t b = a + 1; b < nb.size(); ++b)
      for (size_t c = b + 1; c < nb.size(); ++c) {
        const auto model = affine_through(m[nb[a]], m[nb[b]], m[nb[c]], 1.0f);
        if (!model) continue;
        inliers.clear();
        float error = 0;
        for (int j : nb) {
          const float e = (apply(*model, m[j].source_px) - m[j].target_px).squaredNorm();
          if (e <= tol2) {
            inliers.push_back(j);
            error += e;
          }
        }
        if (inliers.size() > best.size() || (inliers.size() == best.size() && error < best_error)) {
          best = inliers;
          best_error = error;
        }
      }
  if (static_cast<int>(best.size()) < min_support) return std::nullopt;
  return affine_least_squares(m, best);
}

void check(const LocalConsistencyOptions& o, int view_size) {
  if (o.min_support < 3) invalid_argument("local consistency: min_support {} must be at least 3", o.min_support);
  if (o.neighbours < o.min_support)
    invalid_argument("local consistency: {} neighbours cannot give a support of {}", o.neighbours, o.min_support);
  if (!(o.tolerance_px > 0.0f) || !(o.fit_tolerance_px > 0.0f))
    invalid_argument("local consistency: tolerances must be positive");
  if (view_size <= 0) invalid_argument("local consistency: view size {} must be positive", view_size);
}

}  // namespace

Eigen::Vector2f apply(const LocalAffine& a, const Eigen::Vector2f& p) { return a.leftCols<2>() * p + a.col(2); }

std::optional<LocalAffine> fit_local_affine(const std::vector<MatchForVerification>& matches,
                                            const Eigen::Vector3f& where, int view_size,
                                            const LocalConsistencyOptions& o, int exclude) {
  check(o, view_size);
  const float fit_tol = o.fit_tolerance_px * static_cast<float>(view_size) / 256.0f;
  const auto nb = nearest_others(matches, where, exclude, o.neighbours);
  if (static_cast<int>(nb.size()) < o.min_support) return std::nullopt;
  return local_affine(matches, nb, fit_tol, o.min_support);
}

std::vector<bool> locally_consistent(const std::vector<MatchForVerification>& matches, int view_size,
                                     const LocalConsistencyOptions& o) {
  check(o, view_size);
  const float scale = static_cast<float>(view_size) / 256.0f;
  const float tol = o.tolerance_px * scale, fit_tol = o.fit_tolerance_px * scale;
  std::vector<bool> keep(matches.size(), false);
  if (static_cast<int>(matches.size()) <= o.min_support) return keep;
  for (size_t i = 0; i < matches.size(); ++i) {
    const auto nb = nearest_others(matches, matches[i].neighbourhood, static_cast<int>(i), o.neighbours);
    const auto model = local_affine(matches, nb, fit_tol, o.min_support);
    keep[i] = model && (apply(*model, matches[i].source_px) - matches[i].target_px).norm() <= tol;
  }
  return keep;
}

}  // namespace a3d::keypoints
