// The tools' option parser: values, flags, typos and the clip@seconds form several commands take.
#include <gtest/gtest.h>

#include "tools/args.h"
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

// Every flag takes the same spellings in all three programs: --flag, --flag=WORD, --flag true|false
// and --no-flag; the last one given wins.
TEST(Args, FlagsTakeEverySpelling) {
  const std::set<std::string> flags = {"json", "no-lighting"};
  EXPECT_TRUE(Args({"--json"}, flags).has("json"));
  EXPECT_TRUE(Args({"--json=true"}, flags).has("json"));
  EXPECT_TRUE(Args({"--json=yes"}, flags).has("json"));
  EXPECT_FALSE(Args({"--json=false"}, flags).has("json"));
  EXPECT_FALSE(Args({"--json", "false"}, flags).has("json"));
  EXPECT_TRUE(Args({"--json", "true"}, flags).has("json"));
  EXPECT_FALSE(Args({"--no-json"}, flags).has("json"));
  EXPECT_FALSE(Args({"--json", "--no-json"}, flags).has("json"));
  EXPECT_TRUE(Args({"--no-json", "--json"}, flags).has("json"));
  EXPECT_FALSE(Args({}, flags).has("json"));
  // A flag before a positional leaves it a positional (only "true"/"false" are taken as values).
  const Args before({"--json", "job-7"}, flags);
  EXPECT_TRUE(before.has("json"));
  EXPECT_EQ(before.positional(), std::vector<std::string>{"job-7"});
  // A flag whose own name starts with no- is that flag.
  EXPECT_TRUE(Args({"--no-lighting"}, flags).has("no-lighting"));
  EXPECT_FALSE(Args({"--no-lighting=false"}, flags).has("no-lighting"));
  // --no-json counts as the option json for allow_only.
  EXPECT_NO_THROW(Args({"--no-json"}, flags).allow_only({"json"}));
  a3d::test::expect_invalid_argument("--json", [&] { Args({"--json=maybe"}, flags); });
  a3d::test::expect_invalid_argument("--no-json", [&] { Args({"--no-json=true"}, flags); });
  // --no- of an option that is not a flag is just an unknown option.
  a3d::test::expect_invalid_argument("--no-size", [&] { Args({"--no-size", "1"}, flags).allow_only({"size"}); });
}

// --help (or -h) anywhere: allow_only lists the command's options instead of checking them, so a
// command never needs a value for --help or acts on the rest of the line.
TEST(Args, HelpListsTheCommandsOptions) {
  const Args args({"--mesh", "--help"}, {"verbose"});  // --help is not --mesh's value
  EXPECT_TRUE(args.help());
  try {
    args.allow_only({"mesh", "verbose", "size"});
    FAIL() << "allow_only did not throw HelpRequested";
  } catch (const HelpRequested& help) {
    EXPECT_EQ(help.options, (std::vector<std::string>{"--mesh VALUE", "--size VALUE", "--verbose"}));
    const std::string text = help_text("articulate3d-tool solve [options]", "fit the skeleton", help);
    EXPECT_NE(text.find("usage: articulate3d-tool solve"), std::string::npos);
    EXPECT_NE(text.find("  --size VALUE\n"), std::string::npos);
  }
  EXPECT_TRUE(Args({"-h"}).help());
  EXPECT_FALSE(Args({"--size", "3"}).help());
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
