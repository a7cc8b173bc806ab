#include "diffusion/safetensors.h"

#include <fstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::diffusion {
namespace {

TEST(Safetensors, RoundTripsEveryDtypeAndMetadata) {
  const std::string path = a3d::test::temp_dir("st") + "/t.safetensors";
  const at::Tensor f = at::arange(12, at::kFloat).reshape({3, 4});
  const at::Tensor h = at::linspace(-2, 2, 5).to(at::kHalf);
  const at::Tensor b = at::linspace(-3, 3, 7).to(at::kBFloat16);
  const at::Tensor l = at::arange(5, at::kLong).mul(int64_t{1000000000000});
  const at::Tensor u = at::arange(250, 256, at::kLong).to(at::kByte);
  const at::Tensor scalar = at::full({}, 2.5, at::kFloat);
  const at::Tensor d = at::rand({2, 2}, at::kDouble);
  const at::Tensor strided = f.t();  // non-contiguous input must be written in logical order
  write_safetensors(path, {{"f", f}, {"h", h}, {"b", b}, {"l", l}, {"u", u}, {"s", scalar}, {"d", d},
                           {"t", strided}},
                    {{"golden", "x"}, {"params", "{\"a\": 1}"}});
  const auto file = SafetensorsFile::open(path);
  EXPECT_EQ(file.metadata().at("golden"), "x");
  EXPECT_EQ(file.metadata().at("params"), "{\"a\": 1}");
  EXPECT_EQ(file.names(), (std::vector<std::string>{"f", "h", "b", "l", "u", "s", "d", "t"}));
  EXPECT_TRUE(at::equal(file.tensor("f"), f));
  EXPECT_TRUE(at::equal(file.tensor("h"), h));
  EXPECT_TRUE(at::equal(file.tensor("b"), b));
  EXPECT_TRUE(at::equal(file.tensor("l"), l));
  EXPECT_TRUE(at::equal(file.tensor("u"), u));
  EXPECT_TRUE(at::equal(file.tensor("d"), d));
  EXPECT_TRUE(at::equal(file.tensor("t"), strided));
  EXPECT_EQ(file.tensor("s").dim(), 0);
  EXPECT_EQ(file.tensor("s").item<float>(), 2.5f);
  EXPECT_EQ(file.info("b").dtype, at::kBFloat16);
  // Converted on request; same dtype is a view of the mapping, not a copy.
  EXPECT_TRUE(at::equal(file.tensor("h", at::kFloat), h.to(at::kFloat)));
  EXPECT_EQ(file.tensor("f", at::kFloat).data_ptr(), file.tensor("f").data_ptr());
}

TEST(Safetensors, TensorsOutliveTheFileObject) {
  const std::string path = a3d::test::temp_dir("st") + "/t.safetensors";
  write_safetensors(path, {{"x", at::ones({64}, at::kFloat)}});
  at::Tensor x;
  { x = SafetensorsFile::open(path).tensor("x"); }
  EXPECT_EQ(x.sum().item<float>(), 64.f);
  x.mul_(2);  // copy-on-write: the file keeps its bytes
  EXPECT_EQ(SafetensorsFile::open(path).tensor("x").sum().item<float>(), 64.f);
}

TEST(Safetensors, ReadsAReferenceGolden) {
  const auto file = SafetensorsFile::open(a3d::test::shared_path("goldens/tiny/unet_f4.safetensors"));
  EXPECT_EQ(file.metadata().at("golden"), "unet_f4");
  EXPECT_EQ(file.tensor("x").sizes(), (at::IntArrayRef{4, 4, 16, 16}));
  EXPECT_EQ(file.tensor("timesteps").scalar_type(), at::kLong);
  EXPECT_TRUE(at::isfinite(file.tensor("eps")).all().item<bool>());
}

void write_raw(const std::string& path, const std::string& header, size_t data_bytes) {
  std::ofstream out(path, std::ios::binary);
  uint64_t n = header.size();
  out.write(reinterpret_cast<const char*>(&n), 8);
  out << header << std::string(data_bytes, '\0');
}

// Opening `path` and reading tensor "a" fails with `code` and a message containing `needle`.
void expect_open_error(const std::string& path, ErrorCode code, const std::string& needle) {
  SCOPED_TRACE(path);
  a3d::test::expect_error(code, needle, [&] { (void)SafetensorsFile::open(path).tensor("a"); });
}

TEST(Safetensors, BadFilesGiveErrorsNamingTheProblem) {
  const std::string dir = a3d::test::temp_dir("st");
  expect_open_error(dir + "/missing.safetensors", ErrorCode::kNotFound, "missing.safetensors");
  write_raw(dir + "/short", "", 0);
  { std::ofstream(dir + "/tiny") << "abc"; }
  expect_open_error(dir + "/tiny", ErrorCode::kInvalidArgument, "shorter");
  write_raw(dir + "/json", "{not json", 0);
  expect_open_error(dir + "/json", ErrorCode::kInvalidArgument, "JSON");
  write_raw(dir + "/range", R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", 8);
  expect_open_error(dir + "/range", ErrorCode::kInvalidArgument, "'a'");
  write_raw(dir + "/dtype", R"({"a":{"dtype":"U32","shape":[1],"data_offsets":[0,4]}})", 4);
  expect_open_error(dir + "/dtype", ErrorCode::kInvalidArgument, "U32");
  write_raw(dir + "/ok", R"({"b":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", 4);
  expect_open_error(dir + "/ok", ErrorCode::kNotFound, "'a'");
  {
    std::ofstream out(dir + "/len", std::ios::binary);
    uint64_t n = 1ull << 40;
    out.write(reinterpret_cast<const char*>(&n), 8);
  }
  expect_open_error(dir + "/len", ErrorCode::kInvalidArgument, "header length");
}

}  // namespace
}  // namespace a3d::diffusion
