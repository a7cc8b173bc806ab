// The tools' option parser: values, flags, typos and the clip@seconds form several commands take.
#include <gtest/gtest.h>

#include "args.h"
#include "core/error.h"
#include "support/expect_error.h"

namespace a3d::tools {
namespace {

TEST(Args, ValuesFlagsAndUnknownOptions) {
  const Args args({"--size", "256", "--verbose", "mesh.glb", "--prompt", "a", "--prompt", "b"}, {"verbose"});
  EXPECT_EQ(args.get_int("size", 0), 256);
  EXPECT_TRUE(args.has("verbose"));
  EXPECT_EQ(args.positional(), std::vector<std::string>{"mesh.glb"});
  EXPECT_EQ(args.get_all("prompt"), (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(args.get("missing", "fallback"), "fallback");
  EXPECT_THROW(args.allow_only({"size", "verbose"}), Error);
  EXPECT_NO_THROW(args.allow_only({"size", "verbose", "prompt"}));
  EXPECT_THROW(Args({"--size", "big"}).get_int("size", 0), Error);
}

TEST(ParseClipAt, AcceptsClipAtSecondsAndABareClipWhenAllowed) {
  const ClipAt sit = parse_clip_at("pose", "sit@1.25", true);
  EXPECT_EQ(sit.clip, "sit");
  ASSERT_TRUE(sit.seconds.has_value());
  EXPECT_FLOAT_EQ(*sit.seconds, 1.25f);
  // A clip name may itself contain '@': the last one separates the time.
  const ClipAt odd = parse_clip_at("pose", "Armature@Walk@0.5", true);
  EXPECT_EQ(odd.clip, "Armature@Walk");
  EXPECT_FLOAT_EQ(*odd.seconds, 0.5f);
  const ClipAt bare = parse_clip_at("pose", "walk", false);
  EXPECT_EQ(bare.clip, "walk");
  EXPECT_FALSE(bare.seconds.has_value());
}

TEST(ParseClipAt, RejectsMalformedValuesNamingTheOption) {
  for (const char* bad : {"walk", "walk@", "@1.0", "walk@soon", "walk@1.0s", "walk@nan", "walk@inf", ""}) {
    SCOPED_TRACE(bad);
    a3d::test::expect_invalid_argument("--target-clip", [&] { parse_clip_at("target-clip", bad, true); });
  }
  EXPECT_THROW(parse_clip_at("pose", "", false), Error);
}

}  // namespace
}  // namespace a3d::tools
