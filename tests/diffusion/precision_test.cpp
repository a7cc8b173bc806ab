// The precision setting: parsing, auto's resolution for both CPU branches (flags injected), each
// mode forced at load, and bf16 against the f32 reference goldens within tolerances measured on
// this model (benchmarks/diffusion/REPORT.md, "bf16 accuracy").
#include <cstdio>

#include <gtest/gtest.h>

#include "core/error.h"
#include "diffusion/model.h"
#include "diffusion/precision.h"
#include "parity.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

using test::golden;

TEST(Precision, ParsesAndPrintsEachMode) {
  for (const Precision p : {Precision::kF32, Precision::kBF16, Precision::kAuto})
    EXPECT_EQ(parse_precision(to_string(p)), p);
  a3d::test::expect_invalid_argument("fp16", [] { parse_precision("fp16"); });
}

TEST(Precision, AutoPicksBf16OnlyWithNativeBf16) {
  CpuFeatures none, avx, amx;
  avx.avx512_bf16 = true;
  amx.amx_bf16 = true;
  EXPECT_EQ(resolve_precision(Precision::kAuto, none), Precision::kF32);
  EXPECT_EQ(resolve_precision(Precision::kAuto, avx), Precision::kBF16);
  EXPECT_EQ(resolve_precision(Precision::kAuto, amx), Precision::kBF16);
  // Forced modes ignore the CPU.
  EXPECT_EQ(resolve_precision(Precision::kBF16, none), Precision::kBF16);
  EXPECT_EQ(resolve_precision(Precision::kF32, avx), Precision::kF32);
  EXPECT_EQ(compute_dtype(Precision::kBF16), at::kBFloat16);
  EXPECT_EQ(compute_dtype(Precision::kF32), at::kFloat);
  EXPECT_THROW(compute_dtype(Precision::kAuto), Error);
}

ModelParts parts_in(Precision p) {
  ModelParts parts;
  parts.tokenizer = false;
  parts.precision = p;
  return parts;
}

TEST(Precision, LoadResolvesEachModeAndReturnsF32) {
  const at::Tensor z = golden("tiny/vae_decode").tensor("z_unscaled");
  const Precision detected = detect_cpu_features().has_native_bf16() ? Precision::kBF16 : Precision::kF32;
  for (const auto& [requested, expected] : {std::pair{Precision::kF32, Precision::kF32},
                                            std::pair{Precision::kBF16, Precision::kBF16},
                                            std::pair{Precision::kAuto, detected}}) {
    const MvDreamModel m = MvDreamModel::load(test::tiny_dir(), parts_in(requested));
    EXPECT_EQ(m.precision(), expected) << to_string(requested);
    const at::Tensor image = m.vae().decode(z);
    EXPECT_EQ(image.scalar_type(), at::kFloat);
    EXPECT_TRUE(image.is_contiguous());
  }
}

struct Error2 {
  double rel_l2 = 0, max_abs = 0;
};

Error2 error_of(const at::Tensor& actual, const at::Tensor& reference) {
  const at::Tensor a = actual.to(at::kDouble), b = reference.to(at::kDouble);
  Error2 e;
  e.rel_l2 = (a - b).norm().item<double>() / std::max(b.norm().item<double>(), 1e-30);
  e.max_abs = (a - b).abs().max().item<double>() / std::max(b.abs().max().item<double>(), 1e-30);
  return e;
}

// bf16 vs the f32 reference: rel L2 and max |diff| relative to max |reference|. The bounds are
// about 2× what was measured (REPORT.md): bf16 keeps 8 mantissa bits (rounding 2^-9 ≈ 0.2 %), and
// the tiny model's layers of random weights accumulate that to ~1–2 %.
void expect_bf16_close(const char* what, const at::Tensor& actual, const at::Tensor& reference, double rel_l2,
                       double max_rel) {
  ASSERT_TRUE(actual.sizes().equals(reference.sizes())) << what;
  ASSERT_TRUE(at::isfinite(actual).all().item<bool>()) << what;
  const Error2 e = error_of(actual, reference);
  std::printf("    bf16 %-14s rel L2 %.3g (bound %.3g), max |diff| / max |ref| %.3g (bound %.3g)\n", what, e.rel_l2,
              rel_l2, e.max_abs, max_rel);
  EXPECT_LE(e.rel_l2, rel_l2) << what;
  EXPECT_LE(e.max_abs, max_rel) << what;
}

// Measured on the tiny goldens (rel L2 / max): UNet 1.69–1.76 % / 1.2–2.8 %, VAE encode 1.9 % / 2.0 %,
// decode 1.1 % / 1.0 %, text 0.81 % / 1.1 %. Bounds are about 2× that.
constexpr double kUNetRelL2 = 0.035, kUNetMax = 0.05;
constexpr double kVaeRelL2 = 0.035, kVaeMax = 0.04;
constexpr double kTextRelL2 = 0.016, kTextMax = 0.022;

class Bf16Goldens : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { model_ = new MvDreamModel(MvDreamModel::load(test::tiny_dir(), parts_in(Precision::kBF16))); }
  static void TearDownTestSuite() {
    delete model_;
    model_ = nullptr;
  }
  static MvDreamModel* model_;
};
MvDreamModel* Bf16Goldens::model_ = nullptr;

TEST_F(Bf16Goldens, UNetWithinMeasuredTolerance) {
  for (const char* name : {"unet_f4", "unet_f8", "unet_f4_cfg", "unet_f4_tmix", "unet_f1_nocam"}) {
    const auto g = golden(std::string("tiny/") + name);
    std::optional<at::Tensor> camera;
    if (g.contains("camera")) camera = g.tensor("camera");
    const at::Tensor eps = model_->unet().forward(g.tensor("x"), g.tensor("timesteps"), g.tensor("context"), camera,
                                                  g.tensor("num_frames").item<int64_t>());
    EXPECT_EQ(eps.scalar_type(), at::kFloat);
    expect_bf16_close(name, eps, g.tensor("eps"), kUNetRelL2, kUNetMax);
  }
}

TEST_F(Bf16Goldens, VaeAndTextWithinMeasuredTolerance) {
  const auto enc = golden("tiny/vae_encode");
  expect_bf16_close("vae encode", model_->vae().encode(enc.tensor("image")).mean, enc.tensor("mean"), kVaeRelL2, kVaeMax);
  const auto dec = golden("tiny/vae_decode");
  expect_bf16_close("vae decode", model_->vae().decode(dec.tensor("z_unscaled")), dec.tensor("image"), kVaeRelL2,
                    kVaeMax);
  const auto text = golden("tiny/text_encoder");
  expect_bf16_close("text context", model_->text().encode(text.tensor("tokens")), text.tensor("context"), kTextRelL2,
                    kTextMax);
}

}  // namespace
}  // namespace a3d::diffusion
