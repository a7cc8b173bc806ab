// Analysis by synthesis, the tail's refinement after the first solve: render the current pose,
// match those renders against the targets, lift the matches onto the surface under the current
// pose, and solve again from it; repeat until the pose stops changing or the round budget ends.
//
// Correspondences found once against the rest-pose renders miss the limbs that moved far: their
// appearance in the target no longer resembles the rest render, so their matches are few or wrong
// and the solve from rest settles part of the way. Matched against a render that already shows the
// limb part of the way there, they are found. The authors' solve re-detects keypoints against the
// current pose at every iteration; this is the image-target analogue, for every matcher.
#pragma once

#include <string>
#include <vector>

#include "keypoints/silhouette.h"

namespace a3d::pipeline {

struct RefineOptions {
  int max_rounds = 3;  // rounds after the first solve; 0 = the single-pass tail
  // Robust-loss annealing of each round's solve. A round starts near its answer, so the wide
  // first scale of the first solve is not needed.
  std::vector<double> loss_scales_px{8.0, 3.0};
  // The refinement has converged when no joint moved more than this share of the rest-pose
  // bounding-box diagonal (%) in a round.
  double min_joint_change_percent = 0.1;
  // Each round solves over its own matches and those of every earlier round (a match is a fact
  // about the target — this surface point shows at that pixel — whichever render found it).
  bool accumulate = true;
  // How the kept round is chosen: by the silhouette overlap of its render with the targets, by
  // the evidence of every round's matches together (truncated squared reprojection error over
  // their union, at `evidence_scale_px`), or by how like the targets its render looks
  // (image_distance in job.h).
  enum class Choice { kSilhouette, kEvidence, kImage };
  Choice choice = Choice::kEvidence;
  double evidence_scale_px = 3.0;
  // Under kEvidence only the poses whose silhouette overlap is within this of the best one
  // compete on the evidence (matches can be fitted by a wrong pose, the silhouette cannot).
  double silhouette_margin = 0.01;
  // The rest pose competes too (chosen_round −1 when it wins).
  bool rest_candidate = true;
  // Silhouette pairs (keypoints/silhouette.h) from each round's render join that round's solve;
  // they depend on the pose, so they never join the evidence that chooses the round.
  bool silhouette = true;
  keypoints::SilhouetteOptions silhouette_pairs;
  // After the main chain of rounds, a second chain may start from the rest pose rolled ±90° onto
  // its side (job.h, rolled_starts): a body that fell over shows surface that no render of an
  // upright pose shows, so no round from upright finds its matches. A start is tried where its
  // render overlaps the target silhouettes by more than `start_margin` above every round so far,
  // or every round's overlap is below `poor_overlap`; each tried start runs one round, and the one
  // whose round found the most matches runs on to the round budget. Their rounds compete in the
  // choice with the others.
  bool rolled_starts = true;
  double start_margin = 0.0;
  double poor_overlap = 0.75;
};

// One solve of the tail, as reported in the result and the job's log.
struct RefineRound {
  int round = 0;                       // 0 = the first solve, against the rest-pose renders
  std::string start;                   // the alternative start of this round's chain; "" = the first solve
  size_t correspondences = 0;
  double silhouette_iou = 0;           // mean over views: the solved pose's render vs the target masks
  double max_joint_change_percent = 0; // the largest joint move of this round (% of the bbox diagonal)
  double reprojection_px = 0;          // mean over the round's own correspondences, after its solve
  double evidence_cost = 0;            // Choice::kEvidence's score of the round's pose (lower is better)
  double image_distance = 0;           // Choice::kImage's score of the round's render (lower is better)
  double seconds = 0;
  std::string note;                    // why this round ended the refinement or its annealing, if it did
};

}  // namespace a3d::pipeline
