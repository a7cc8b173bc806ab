// Geometric verification of image matches under an ARTICULATED change. A pose change moves each
// body part rigidly but the parts differently, so no single homography or fundamental matrix
// explains the true matches. What does hold is local: matches on the same small patch of surface
// move together, approximately by one affine map of the image. A match is kept when the affine
// map fitted (robustly) to its nearest neighbouring matches, without the match itself, predicts
// its target position.
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

namespace a3d::keypoints {

struct LocalConsistencyOptions {
  int neighbours = 10;           // nearest other matches that vote on a match
  int min_support = 4;           // neighbours that must agree with the local affine (≥ 3)
  float tolerance_px = 4.0f;     // prediction error allowed, in pixels of a 256-px view
  float fit_tolerance_px = 3.0f; // RANSAC inlier distance among the neighbours, 256-px pixels
};

// One match to verify. `neighbourhood` is where nearness is measured: the source pixel, or
// better the anchor's rest-pose 3D position (then the front and hind legs that overlap in the
// image are not neighbours).
struct MatchForVerification {
  Eigen::Vector2f source_px, target_px;
  Eigen::Vector3f neighbourhood;
};

// Per match: true when its neighbourhood's local affine agrees with it. `view_size` (pixels of
// the longer image side) scales the pixel tolerances. Deterministic.
std::vector<bool> locally_consistent(const std::vector<MatchForVerification>& matches, int view_size,
                                     const LocalConsistencyOptions& options = {});

// An image affine map, source pixel → target pixel: [linear part | translation].
using LocalAffine = Eigen::Matrix<float, 2, 3>;
Eigen::Vector2f apply(const LocalAffine& affine, const Eigen::Vector2f& source_px);

// The robust local affine at `where` (a point of neighbourhood space): fitted to the
// `options.neighbours` matches nearest to it, leaving out match `exclude` (−1 = none), with at
// least `options.min_support` of them agreeing within the fit tolerance. Nothing otherwise. This
// is the model `locally_consistent` tests each match against; guided matching predicts with it.
std::optional<LocalAffine> fit_local_affine(const std::vector<MatchForVerification>& matches,
                                            const Eigen::Vector3f& where, int view_size,
                                            const LocalConsistencyOptions& options = {}, int exclude = -1);

}  // namespace a3d::keypoints
