// Feature matching logic on crafted feature maps: FPS, cosine NN restricted to masks, the mutual
// check, the similarity floor, fusion; and the method choice.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/error.h"
#include "keypoints/find_correspondences.h"
#include "keypoints/features.h"
#include "support/expect_error.h"

namespace a3d::keypoints {
namespace {

cv::Mat full_mask(int size) { return cv::Mat(size, size, CV_8UC1, cv::Scalar(255)); }

// A grid × grid map over a size × size image where cell i carries descriptor `code(i)`.
template <typename Code>
FeatureMap crafted_map(int grid, int size, int channels, Code code) {
  FeatureMap f;
  f.height = f.width = grid;
  f.channels = channels;
  f.image_width = f.image_height = size;
  f.data.assign(static_cast<size_t>(grid) * grid * channels, 0.0f);
  for (int i = 0; i < grid * grid; ++i) {
    const std::vector<float> d = code(i);
    std::copy(d.begin(), d.end(), f.data.begin() + static_cast<size_t>(i) * channels);
  }
  f.normalise_rows();
  return f;
}

// Random unit descriptors, one per cell (nearly orthogonal in 64 dimensions).
std::vector<std::vector<float>> random_codes(int n, int channels, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  std::vector<std::vector<float>> codes(n, std::vector<float>(channels));
  for (auto& c : codes)
    for (float& x : c) x = g(rng);
  return codes;
}

TEST(FarthestPointSampling, SpreadsDeterministicallyOverTheMask) {
  cv::Mat mask = cv::Mat::zeros(64, 64, CV_8UC1);
  mask(cv::Rect(10, 20, 40, 30)).setTo(255);
  const auto a = farthest_point_samples(mask, 12);
  const auto b = farthest_point_samples(mask, 12);
  ASSERT_EQ(a.size(), 12u);
  EXPECT_EQ(a, b);
  float min_gap = 1e9f;
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_TRUE(mask.at<uint8_t>(static_cast<int>(a[i].y()), static_cast<int>(a[i].x())));
    for (size_t j = 0; j < i; ++j) min_gap = std::min(min_gap, (a[i] - a[j]).norm());
  }
  // 12 points over a 40 × 30 box: the greedy cover keeps them well apart (a regular 4 × 3 grid
  // would be 10 apart).
  EXPECT_GT(min_gap, 8.0f);
  // The first point is the one nearest the centroid (30, 35).
  EXPECT_LT((a[0] - Eigen::Vector2f(30, 35)).norm(), 1.0f);
  EXPECT_EQ(farthest_point_samples(mask, 5000).size(), 1200u);
  EXPECT_TRUE(farthest_point_samples(cv::Mat::zeros(8, 8, CV_8UC1), 4).empty());
}

TEST(FeatureMatching, PermutedDescriptorsAreMatchedExactly) {
  const int grid = 16, size = 128;
  const auto codes = random_codes(grid * grid, 64, 1);
  // The target shows the source shifted by (3, 2) cells.
  const auto src = crafted_map(grid, size, 64, [&](int i) { return codes[i]; });
  const auto tgt = crafted_map(grid, size, 64, [&](int i) {
    const int r = i / grid, c = i % grid;
    return codes[((r + grid - 2) % grid) * grid + (c + grid - 3) % grid];
  });
  std::vector<Eigen::Vector2f> queries;
  for (int r = 0; r < grid; r += 3)
    for (int c = 0; c < grid; c += 3) queries.push_back(src.cell_centre(r, c) + Eigen::Vector2f(1.3f, -0.7f));
  const auto matches = match_features(src, full_mask(size), tgt, full_mask(size), queries);
  ASSERT_EQ(matches.size(), queries.size());
  for (const auto& m : matches) {
    const Eigen::Vector2i qc = src.cell_of(m.source_px);
    const Eigen::Vector2f expected = tgt.cell_centre((qc.y() + 2) % grid, (qc.x() + 3) % grid);
    EXPECT_EQ(m.target_px, expected);
    EXPECT_NEAR(m.similarity, 1.0f, 1e-5f);
    EXPECT_TRUE(m.passed_cycle);
  }
}

TEST(FeatureMatching, TargetCandidatesAreRestrictedToTheTargetMask) {
  const int grid = 8, size = 64;
  const auto codes = random_codes(grid * grid, 32, 2);
  const auto src = crafted_map(grid, size, 32, [&](int i) { return codes[i]; });
  const auto tgt = src;
  cv::Mat tmask = full_mask(size);
  tmask(cv::Rect(0, 0, 32, 64)).setTo(0);  // left half of the target is background
  const std::vector<Eigen::Vector2f> queries = {src.cell_centre(4, 1), src.cell_centre(4, 6)};
  FeatureMatchOptions o;
  o.min_similarity = -1.0f;
  o.mutual = false;
  const auto matches = match_features(src, full_mask(size), tgt, tmask, queries, o);
  ASSERT_EQ(matches.size(), 2u);
  EXPECT_GE(matches[0].target_px.x(), 32.0f);  // its true match is masked out: some right-half cell
  EXPECT_LT(matches[0].similarity, 0.9f);
  EXPECT_EQ(matches[1].target_px, tgt.cell_centre(4, 6));
}

TEST(FeatureMatching, MutualCheckRejectsMatchesThatDoNotMapBack) {
  const int grid = 8, size = 64;
  const auto codes = random_codes(grid * grid, 32, 3);
  // Source cells 10 and 50 both resemble target cell 10; cell 10 is the closer one, so the
  // query at 50 fails the cycle check (its match maps back to cell 10, far from 50).
  auto src_codes = codes;
  for (int k = 0; k < 32; ++k) src_codes[50][k] = codes[10][k] + 0.3f * codes[50][k];
  const auto src = crafted_map(grid, size, 32, [&](int i) { return src_codes[i]; });
  const auto tgt = crafted_map(grid, size, 32, [&](int i) { return codes[i]; });
  const std::vector<Eigen::Vector2f> queries = {src.cell_centre(1, 2), src.cell_centre(6, 2)};
  FeatureMatchOptions o;
  o.min_similarity = 0.0f;
  const auto mutual = match_features(src, full_mask(size), tgt, full_mask(size), queries, o);
  ASSERT_EQ(mutual.size(), 1u);
  EXPECT_EQ(mutual[0].source_px, src.cell_centre(1, 2));
  o.mutual = false;
  const auto forward = match_features(src, full_mask(size), tgt, full_mask(size), queries, o);
  ASSERT_EQ(forward.size(), 2u);
  EXPECT_EQ(forward[1].target_px, tgt.cell_centre(1, 2));  // the wrong match the cycle check catches
  // A tolerance wide enough to cover the round trip lets it through.
  o.mutual = true;
  o.cycle_tolerance_cells = 5;
  EXPECT_EQ(match_features(src, full_mask(size), tgt, full_mask(size), queries, o).size(), 2u);
}

TEST(FeatureMatching, SimilarityFloorDropsWeakMatches) {
  const int grid = 4, size = 32;
  // Every target descriptor is at a known angle to its source: cos = 0.2 · i / 15 + 0.75 for cell i.
  const auto src = crafted_map(grid, size, 2, [](int) { return std::vector<float>{1.0f, 0.0f}; });
  const auto tgt = crafted_map(grid, size, 2, [](int i) {
    const float c = 0.75f + 0.2f * i / 15.0f;
    return std::vector<float>{c, std::sqrt(1 - c * c)};
  });
  std::vector<Eigen::Vector2f> queries = {src.cell_centre(0, 0)};
  FeatureMatchOptions o;
  o.mutual = false;
  o.min_similarity = 0.9f;
  auto m = match_features(src, full_mask(size), tgt, full_mask(size), queries, o);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_NEAR(m[0].similarity, 0.95f, 1e-5f);
  EXPECT_EQ(m[0].target_px, tgt.cell_centre(3, 3));
  o.min_similarity = 0.96f;
  EXPECT_TRUE(match_features(src, full_mask(size), tgt, full_mask(size), queries, o).empty());
}

TEST(FeatureFusion, FusedCosineIsTheMeanOfTheTwoCosines) {
  const auto a1 = random_codes(4, 16, 7), b1 = random_codes(4, 24, 8);
  const auto fa = crafted_map(2, 16, 16, [&](int i) { return a1[i]; });
  const auto fb = crafted_map(2, 16, 24, [&](int i) { return b1[i]; });
  const auto fused = fuse_features(fa, fb);
  EXPECT_EQ(fused.channels, 40);
  auto cosine = [](const FeatureMap& f, int i, int j) {
    float s = 0;
    for (int k = 0; k < f.channels; ++k) s += f.data[i * f.channels + k] * f.data[j * f.channels + k];
    return s;
  };
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(cosine(fused, i, i), 1.0f, 1e-5f);
    for (int j = 0; j < 4; ++j)
      EXPECT_NEAR(cosine(fused, i, j), 0.5f * (cosine(fa, i, j) + cosine(fb, i, j)), 1e-5f);
  }
  auto other = fb;
  other.height = other.width = 1;
  EXPECT_THROW(fuse_features(fa, other), Error);
}

TEST(FeatureMatching, InconsistentMapsAreRejected) {
  auto f = crafted_map(4, 32, 8, [](int) { return std::vector<float>(8, 1.0f); });
  auto g = crafted_map(4, 32, 6, [](int) { return std::vector<float>(6, 1.0f); });
  const std::vector<Eigen::Vector2f> q = {{3, 3}};
  EXPECT_THROW(match_features(f, full_mask(32), g, full_mask(32), q), Error);
  f.data.pop_back();
  EXPECT_THROW(match_features(f, full_mask(32), f, full_mask(32), q), Error);
}

class FakeExtractor : public FeatureExtractor {
 public:
  std::vector<FeatureMap> extract(const std::vector<cv::Mat>&, const std::vector<render::Camera>&) const override {
    return {};
  }
  std::string describe() const override { return "fake"; }
};

class RandomWeightsExtractor : public FakeExtractor {
 public:
  bool trained() const override { return false; }
};

TEST(MethodChoice, AutoPrefersSuperAnimalForQuadrupedsThenFeaturesThenClassical) {
  CorrespondenceRequest r;
  KeypointModels none;
  KeypointModels features{nullptr, std::make_shared<FakeExtractor>()};
  EXPECT_EQ(choose_method(r, none).method, Method::kClassical);
  EXPECT_EQ(choose_method(r, features).method, Method::kFeatures);
  EXPECT_NE(choose_method(r, features).reason.find("no SuperAnimal model"), std::string::npos);
  r.category = "a horse";
  EXPECT_EQ(choose_method(r, features).method, Method::kFeatures);  // no SuperAnimal loaded
  r.method = Method::kSuperAnimal;
  // An explicit SuperAnimal request without a model fails.
  a3d::test::expect_error(ErrorCode::kFailedPrecondition, "", [&] { choose_method(r, features); });
  r.method = Method::kFeatures;
  EXPECT_THROW(choose_method(r, none), Error);
  r.method = Method::kClassical;
  EXPECT_EQ(choose_method(r, features).method, Method::kClassical);
  EXPECT_EQ(parse_method("features"), Method::kFeatures);
  EXPECT_THROW(parse_method("sift"), Error);
}

// Features of an init-weights model (seeded random weights) match noise: auto passes them over
// for the classical matcher and says why; asking for them by name still runs them.
TEST(MethodChoice, AutoPassesOverFeaturesOfRandomWeights) {
  CorrespondenceRequest r;
  const KeypointModels random{nullptr, std::make_shared<RandomWeightsExtractor>()};
  const MethodChoice choice = choose_method(r, random);
  EXPECT_EQ(choice.method, Method::kClassical);
  EXPECT_NE(choice.reason.find("random weights (init-weights)"), std::string::npos) << choice.reason;
  r.method = Method::kFeatures;
  EXPECT_EQ(choose_method(r, random).method, Method::kFeatures);
}

TEST(MethodChoice, QuadrupedsAreRecognisedByCategoryOrByFourNamedLegs) {
  asset::Asset a;
  a.name = "thing";
  EXPECT_FALSE(is_quadruped(a));
  EXPECT_TRUE(is_quadruped(a, "golden retriever dog"));
  EXPECT_FALSE(is_quadruped(a, "eagle"));
  for (const char* n : {"leg_front_left_1", "leg_front_right_1", "leg_back_left_1", "leg_back_right_1"})
    a.skeleton.joints.push_back({n});
  EXPECT_TRUE(is_quadruped(a));
  a.skeleton.joints.pop_back();
  EXPECT_FALSE(is_quadruped(a));
}

}  // namespace
}  // namespace a3d::keypoints
