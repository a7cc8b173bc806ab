#include <gtest/gtest.h>

#include <thread>

#include "core/error.h"
#include "core/progress.h"
#include "core/sha256.h"

namespace a3d {
namespace {

// FIPS 180-2 test vectors; the incremental digest of pieces equals the one-shot digest.
TEST(Sha256, MatchesTheStandardVectorsWholeAndInPieces) {
  EXPECT_EQ(sha256_hex(std::string_view()),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex(std::string_view("abc")),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  const std::string two_blocks = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
  EXPECT_EQ(sha256_hex(two_blocks), "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  const std::vector<uint8_t> bytes(two_blocks.begin(), two_blocks.end());
  EXPECT_EQ(sha256_hex(std::span<const uint8_t>(bytes)), sha256_hex(two_blocks));
  Sha256 pieces;
  const std::string million(1000000, 'a');
  for (size_t at = 0; at < million.size(); at += 4093)
    pieces.update(million.data() + at, std::min<size_t>(4093, million.size() - at));
  EXPECT_EQ(pieces.hex_digest(), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  EXPECT_TRUE(is_sha256_hex(sha256_hex(std::string_view("x"))));
  EXPECT_FALSE(is_sha256_hex(std::string(64, 'A')));  // upper case is not our spelling
  EXPECT_FALSE(is_sha256_hex(std::string(63, 'a')));
}

TEST(Error, CarriesCodeAndFormattedMessage) {
  try {
    invalid_argument("view {}: size {} exceeds the limit {}", 3, 9000, 4096);
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_STREQ(e.what(), "view 3: size 9000 exceeds the limit 4096");
  }
}

TEST(Error, ContextKeepsCode) {
  try {
    try {
      not_found("key 'x' missing");
    } catch (const Error& e) {
      rethrow_with_context(e, "weights.safetensors");
    }
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_STREQ(e.what(), "weights.safetensors: key 'x' missing");
  }
}

TEST(CancellationToken, CopiesShareTheFlag) {
  CancellationToken a;
  CancellationToken b = a;
  EXPECT_FALSE(b.cancelled());
  EXPECT_NO_THROW(b.throw_if_cancelled());
  a.cancel();
  EXPECT_TRUE(b.cancelled());
  try {
    b.throw_if_cancelled("denoising");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCancelled);
    EXPECT_STREQ(e.what(), "denoising cancelled");
  }
}

TEST(CancellationToken, DeadlineFires) {
  CancellationToken t;
  t.set_deadline(std::chrono::steady_clock::now() + std::chrono::milliseconds(5));
  EXPECT_FALSE(t.cancelled());
  std::this_thread::sleep_for(std::chrono::milliseconds(10));
  EXPECT_TRUE(t.cancelled());
  try {
    t.throw_if_cancelled("solve");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kDeadlineExceeded);
  }
}

TEST(StageClock, EtaExtrapolatesLinearly) {
  StageClock clock("inversion");
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ProgressEvent e = clock.event(1, 5, "inversion");
  EXPECT_EQ(e.stage, "inversion");
  EXPECT_EQ(e.step, 1);
  EXPECT_EQ(e.total, 5);
  EXPECT_GE(e.elapsed_s, 0.02);
  EXPECT_NEAR(e.eta_s, 4 * e.elapsed_s, 1e-9);
  EXPECT_LT(clock.event(0, 0).eta_s, 0);
}

}  // namespace
}  // namespace a3d
