// Model directories: config parsing, key validation errors that name the key and the file, and
// run-module end to end on the goldens.
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "diffusion/config.h"
#include "diffusion/model.h"
#include "tools/run_module.h"
#include "parity.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

namespace fs = std::filesystem;
using test::close_to_golden;
using test::golden;

// A copy of the tiny model directory whose weights went through `edit`.
std::string edited_tiny(const std::function<void(NamedTensors&)>& edit) {
  const std::string dir = a3d::test::temp_dir("model");
  const auto file = SafetensorsFile::open(test::tiny_dir() + "/weights.safetensors");
  NamedTensors tensors;
  for (const auto& name : file.names()) tensors.emplace_back(name, file.tensor(name));
  edit(tensors);
  write_safetensors(dir + "/weights.safetensors", tensors);
  fs::copy_file(test::tiny_dir() + "/model.json", dir + "/model.json");
  fs::copy_file(test::tiny_dir() + "/bpe_simple_vocab_16e6.txt.gz", dir + "/bpe_simple_vocab_16e6.txt.gz");
  return dir;
}

void expect_load_error(const std::string& dir, ErrorCode code, const std::vector<std::string>& needles) {
  try {
    MvDreamModel::load(dir);
    ADD_FAILURE() << "loaded " << dir;
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), code) << e.what();
    for (const auto& n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  }
}

TEST(ModelDir, ConfigRoundTripsAndValidates) {
  const ModelConfig tiny = load_model_config(test::tiny_dir() + "/model.json");
  EXPECT_EQ(tiny.unet.model_channels, 32);
  EXPECT_EQ(tiny.unet.channel_mult, (std::vector<int64_t>{1, 2, 2}));
  EXPECT_EQ(tiny.text.layers_run(), 2);
  const ModelConfig builtin = named_model_config("tiny");
  EXPECT_EQ(to_json(builtin), to_json(tiny));
  EXPECT_EQ(to_json(parse_model_config(to_json(full_size_config()), "full")), to_json(full_size_config()));
  EXPECT_EQ(full_size_config().unet.heads_for(1280), 20);
  nlohmann::json bad = to_json(tiny);
  bad["unet"]["model_channels"] = 48;  // 48 is not a multiple of 32
  EXPECT_THROW(parse_model_config(bad, "x"), Error);
  bad = to_json(tiny);
  bad["text"]["layer"] = "first";
  EXPECT_THROW(parse_model_config(bad, "x"), Error);
  bad = to_json(tiny);
  bad.erase("vae");
  EXPECT_THROW(parse_model_config(bad, "x"), Error);
  bad = to_json(tiny);
  bad["unet"]["channel_mult"] = "oops";
  a3d::test::expect_invalid_argument("channel_mult", [&] { parse_model_config(bad, "cfg.json"); });
  EXPECT_THROW(named_model_config("no-such-config"), Error);
}

TEST(ModelDir, InitWeightsWritesExactlyTheReferenceKeysAndShapes) {
  const std::string dir = a3d::test::temp_dir("init");
  write_random_model(named_model_config("tiny"), 5, dir, "");
  const auto mine = SafetensorsFile::open(dir + "/weights.safetensors");
  const auto reference = SafetensorsFile::open(test::tiny_dir() + "/weights.safetensors");
  EXPECT_EQ(mine.names().size(), reference.names().size());
  for (const auto& name : reference.names()) {
    ASSERT_TRUE(mine.contains(name)) << name;
    EXPECT_EQ(mine.info(name).shape, reference.info(name).shape) << name;
  }
  // The schedule buffers are the reference's values, not random.
  EXPECT_TRUE(at::allclose(mine.tensor("posterior_log_variance_clipped"),
                           reference.tensor("posterior_log_variance_clipped"), 1e-5, 1e-6));
  EXPECT_TRUE(at::allclose(mine.tensor("sqrt_recipm1_alphas_cumprod"), reference.tensor("sqrt_recipm1_alphas_cumprod"),
                           1e-5, 1e-6));
  // model.json says the weights are random, so the automatic keypoint choice can pass them over;
  // a converted checkpoint's config (the goldens' tiny model) does not.
  EXPECT_TRUE(load_model_config(dir + "/model.json").random_weights);
  EXPECT_FALSE(load_model_config(test::tiny_dir() + "/model.json").random_weights);
  EXPECT_TRUE(MvDreamModel::random(named_model_config("tiny"), 1, {}).config().random_weights);
}

TEST(ModelDir, MissingKeyIsNamed) {
  const std::string key = "model.diffusion_model.input_blocks.4.0.skip_connection.weight";
  const std::string dir = edited_tiny([&](NamedTensors& t) {
    t.erase(std::remove_if(t.begin(), t.end(), [&](const auto& p) { return p.first == key; }), t.end());
  });
  expect_load_error(dir, ErrorCode::kNotFound, {key, "weights.safetensors", "missing"});
}

TEST(ModelDir, MisShapedKeyIsNamed) {
  const std::string key = "first_stage_model.decoder.conv_in.weight";
  const std::string dir = edited_tiny([&](NamedTensors& t) {
    for (auto& [name, tensor] : t)
      if (name == key) tensor = at::zeros({3, 3});
  });
  expect_load_error(dir, ErrorCode::kInvalidArgument, {key, "[3, 3]", "weights.safetensors"});
}

TEST(ModelDir, UnexpectedKeyIsNamedButKnownExtrasAreTolerated) {
  const std::string dir = edited_tiny([](NamedTensors& t) {
    t.emplace_back("model.diffusion_model.extra_block.weight", at::zeros({2}));
  });
  expect_load_error(dir, ErrorCode::kInvalidArgument, {"model.diffusion_model.extra_block.weight", "unexpected"});
  // An attn_mask written by another open_clip version and half-precision storage both load.
  const std::string tolerated = edited_tiny([](NamedTensors& t) {
    t.emplace_back("cond_stage_model.model.attn_mask", at::zeros({77, 77}));
    for (auto& [name, tensor] : t)
      if (name.rfind("first_stage_model.decoder.", 0) == 0) tensor = tensor.to(at::kHalf);
  });
  const MvDreamModel m = MvDreamModel::load(tolerated);
  const auto g = golden("tiny/vae_decode");
  // f16 storage is converted to f32 at load: close to, not equal to, the reference.
  EXPECT_TRUE(at::allclose(m.vae().decode(g.tensor("z_unscaled")), g.tensor("image"), 5e-2, 5e-2));
}

TEST(ModelDir, MissingDirectoryAndVocabAreErrors) {
  expect_load_error(a3d::test::temp_dir("empty") + "/nothing", ErrorCode::kNotFound, {"nothing"});
  const std::string dir = edited_tiny([](NamedTensors&) {});
  fs::remove(dir + "/bpe_simple_vocab_16e6.txt.gz");
  expect_load_error(dir, ErrorCode::kNotFound, {"bpe_simple_vocab_16e6.txt.gz"});
}


TEST(RunModuleTool, UNetOnAGoldenFileEndToEnd) {
  const std::string out = a3d::test::temp_dir("run") + "/eps.safetensors";
  tools::run_module({test::tiny_dir(), "unet", test::tiny_dir() + "/unet_f4_cfg.safetensors", out});
  const auto result = SafetensorsFile::open(out);
  EXPECT_EQ(result.metadata().at("module"), "unet");
  EXPECT_TRUE(close_to_golden(result.tensor("eps"), golden("tiny/unet_f4_cfg").tensor("eps"), {1e-4, 1e-4, 2e-5}));
}

TEST(RunModuleTool, EveryOneShotModuleWritesTheGoldenOutputs) {
  struct Case {
    const char* module;
    const char* golden;
  };
  for (const Case c : {Case{"vae-encode", "vae_encode"}, Case{"vae-decode", "vae_decode"},
                       Case{"text-encode", "text_encoder"}, Case{"unet", "unet_f1_nocam"}}) {
    SCOPED_TRACE(c.module);
    const std::string out = a3d::test::temp_dir("run") + "/out.safetensors";
    const std::string in = test::tiny_dir() + "/" + c.golden + ".safetensors";
    tools::run_module({test::tiny_dir(), c.module, in, out});
    const auto result = SafetensorsFile::open(out);
    const auto g = SafetensorsFile::open(in);
    std::stringstream names(g.metadata().at("outputs"));
    for (std::string name; std::getline(names, name, ',');) {
      ASSERT_TRUE(result.contains(name)) << name;
      EXPECT_TRUE(close_to_golden(result.tensor(name), g.tensor(name), {1e-4, 1e-4, 2e-5})) << name;
    }
  }
}

TEST(RunModuleTool, TokenizeMatchesTheReferenceIds) {
  const std::string out = a3d::test::temp_dir("run") + "/ids.safetensors";
  tools::run_module({test::tiny_dir(), "tokenize", a3d::test::shared_path("goldens/common/tokenizer.json"), out});
  EXPECT_TRUE(at::equal(SafetensorsFile::open(out).tensor("ids"), golden("common/tokenizer").tensor("ids")));
}

TEST(RunModuleTool, BadRequestsAreNamed) {
  const std::string out = a3d::test::temp_dir("run") + "/x.safetensors";
  EXPECT_THROW(tools::run_module({test::tiny_dir(), "bogus", test::tiny_dir() + "/unet_f4.safetensors", out}), Error);
  a3d::test::expect_invalid_argument(
      "'x'", [&] { tools::run_module({test::tiny_dir(), "unet", test::tiny_dir() + "/vae_decode.safetensors", out}); });
}

}  // namespace
}  // namespace a3d::diffusion
