// Local-affine verification on crafted matches: two parts moved by different maps (an articulated
// change no single global model explains), plus gross outliers.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/error.h"
#include "keypoints/local_consistency.h"

namespace a3d::keypoints {
namespace {

Eigen::Vector2f rotate(const Eigen::Vector2f& p, const Eigen::Vector2f& centre, float degrees) {
  const float a = degrees * 3.14159265f / 180.0f;
  const Eigen::Vector2f d = p - centre;
  return centre + Eigen::Vector2f(std::cos(a) * d.x() - std::sin(a) * d.y(), std::sin(a) * d.x() + std::cos(a) * d.y());
}

struct Crafted {
  std::vector<MatchForVerification> matches;
  std::vector<bool> is_true;
};

// A "body" block that shifts by (6, 2) and a "leg" block that swings 35° about its hip; every
// fifth match on each part is replaced by a target far from its true place.
Crafted two_parts_with_outliers() {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> jitter(-0.5f, 0.5f), anywhere(20.0f, 230.0f);
  Crafted c;
  int n = 0;
  auto add = [&](const Eigen::Vector2f& s, const Eigen::Vector2f& t) {
    const bool outlier = (n++ % 5) == 4;
    Eigen::Vector2f target = t + Eigen::Vector2f(jitter(rng), jitter(rng));
    if (outlier) {
      do target = Eigen::Vector2f(anywhere(rng), anywhere(rng));
      while ((target - t).norm() < 20.0f);
    }
    c.matches.push_back({s, target, Eigen::Vector3f(s.x(), s.y(), 0.0f)});
    c.is_true.push_back(!outlier);
  };
  for (int y = 60; y < 120; y += 9)
    for (int x = 40; x < 200; x += 11) add({float(x), float(y)}, {float(x) + 6.0f, float(y) + 2.0f});
  const Eigen::Vector2f hip(170, 125);
  for (int y = 130; y < 220; y += 8)
    for (int x = 160; x < 185; x += 7) add({float(x), float(y)}, rotate({float(x), float(y)}, hip, 35.0f));
  return c;
}

TEST(LocalConsistency, KeepsEveryPartsTrueMatchesAndDropsGrossOutliers) {
  const Crafted c = two_parts_with_outliers();
  const auto keep = locally_consistent(c.matches, 256);
  ASSERT_EQ(keep.size(), c.matches.size());
  int true_kept = 0, true_total = 0, false_kept = 0;
  for (size_t i = 0; i < keep.size(); ++i) {
    if (c.is_true[i]) {
      ++true_total;
      true_kept += keep[i];
    } else {
      false_kept += keep[i];
    }
  }
  EXPECT_EQ(false_kept, 0);
  // The swung leg is a rotation, which one global similarity of the body would not fit.
  EXPECT_GE(true_kept, true_total * 95 / 100) << true_kept << " of " << true_total;
}

TEST(LocalConsistency, IsDeterministicAndScalesItsTolerancesWithTheViewSize) {
  const Crafted c = two_parts_with_outliers();
  EXPECT_EQ(locally_consistent(c.matches, 256), locally_consistent(c.matches, 256));
  // The same configuration drawn twice as large at 512 px keeps the same matches.
  auto doubled = c.matches;
  for (auto& m : doubled) {
    m.source_px *= 2.0f;
    m.target_px *= 2.0f;
    m.neighbourhood *= 2.0f;
  }
  EXPECT_EQ(locally_consistent(doubled, 512), locally_consistent(c.matches, 256));
}

TEST(LocalConsistency, TheLocalAffineAtAPointIsThatPartsMap) {
  const Crafted c = two_parts_with_outliers();
  // Inside the body block the map is the shift by (6, 2); on the leg, the 35° swing about the hip.
  const auto body = fit_local_affine(c.matches, {100.0f, 90.0f, 0.0f}, 256);
  ASSERT_TRUE(body);
  EXPECT_LT((apply(*body, {100.0f, 90.0f}) - Eigen::Vector2f(106.0f, 92.0f)).norm(), 0.5f);
  const auto leg = fit_local_affine(c.matches, {172.0f, 190.0f, 0.0f}, 256);
  ASSERT_TRUE(leg);
  EXPECT_LT((apply(*leg, {172.0f, 190.0f}) - rotate({172.0f, 190.0f}, {170.0f, 125.0f}, 35.0f)).norm(), 0.5f);
  // With too few matches near the point to agree on a map there is none.
  const std::vector<MatchForVerification> three(c.matches.begin(), c.matches.begin() + 3);
  EXPECT_FALSE(fit_local_affine(three, {50.0f, 60.0f, 0.0f}, 256));
}

TEST(LocalConsistency, TooFewMatchesToVoteAreAllRejected) {
  std::vector<MatchForVerification> few;
  for (int i = 0; i < 4; ++i) few.push_back({{float(10 * i), float(i * i)}, {float(10 * i), float(i * i)}, {float(i), 0, 0}});
  for (bool k : locally_consistent(few, 256)) EXPECT_FALSE(k);
  EXPECT_TRUE(locally_consistent({}, 256).empty());
}

TEST(LocalConsistency, BadOptionsAreRejected) {
  LocalConsistencyOptions o;
  o.min_support = 2;
  EXPECT_THROW(locally_consistent({}, 256, o), Error);
  o = {};
  o.neighbours = 3;
  EXPECT_THROW(locally_consistent({}, 256, o), Error);
  o = {};
  o.tolerance_px = 0;
  EXPECT_THROW(locally_consistent({}, 256, o), Error);
  EXPECT_THROW(locally_consistent({}, 0), Error);
}

}  // namespace
}  // namespace a3d::keypoints
