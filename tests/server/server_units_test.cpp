// Unit tests of the server's parts that need no process: configuration, auth, metrics, the job
// store, the error mapping.
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "core/error.h"
#include "server/asset_store.h"
#include "server/auth.h"
#include "server/config.h"
#include "server/error_map.h"
#include "server/image_codec.h"
#include "server/resident.h"
#include "server/job_store_sqlite.h"
#include "server/metrics.h"
#include "server/stage.h"
#include "support/test_support.h"

namespace a3d::server {
namespace {

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    return e.what();
  }
  return "";
}

TEST(Config, FileThenEnvironmentThenFlags) {
  const std::string dir = test::temp_dir("a3d-config");
  std::ofstream(dir + "/c.json") << R"({"max_queue": 7, "light_workers": 5, "log_format": "json"})";
  const ServerConfig c = load_config({"--config", dir + "/c.json", "--light-workers", "9"},
                                     {{"A3D_MAX_QUEUE", "11"}, {"A3D_LIGHT_WORKERS", "6"}});
  EXPECT_EQ(c.max_queue, 11);      // environment over file
  EXPECT_EQ(c.light_workers, 9);   // flag over environment
  EXPECT_EQ(c.log_format, "json"); // file over default
  EXPECT_TRUE(load_config({"--diagnostics"}, {}).diagnostics);
  EXPECT_FALSE(load_config({"--diagnostics=false"}, {}).diagnostics);
}

// A boolean setting is spelt as in the CLI and the tool: --name, --name=WORD, --name true|false
// (two words), --no-name; the environment takes the same words.
TEST(Config, BooleanFlagsTakeEverySpelling) {
  for (const auto& [args, want] : std::vector<std::pair<std::vector<std::string>, bool>>{
           {{"--diagnostics"}, true},
           {{"--diagnostics", "true"}, true},
           {{"--diagnostics", "false"}, false},
           {{"--diagnostics=true"}, true},
           {{"--diagnostics=no"}, false},
           {{"--diagnostics", "--no-diagnostics"}, false},
           {{"--no-diagnostics", "--diagnostics=on"}, true}}) {
    std::string joined;
    for (const std::string& a : args) joined += a + " ";
    EXPECT_EQ(load_config(args, {}).diagnostics, want) << joined;
  }
  // Two words and a value setting after it: the boolean does not swallow the next flag.
  const ServerConfig c = load_config({"--reflection", "false", "--max-queue", "3"}, {});
  EXPECT_FALSE(c.reflection);
  EXPECT_EQ(c.max_queue, 3);
  EXPECT_TRUE(load_config({}, {{"A3D_DIAGNOSTICS", "yes"}}).diagnostics);
  EXPECT_NE(error_of([] { load_config({"--diagnostics=maybe"}, {}); }).find("--diagnostics"), std::string::npos);
  EXPECT_NE(error_of([] { load_config({"--no-diagnostics=true"}, {}); }).find("takes no value"), std::string::npos);
  // --no- only negates booleans.
  EXPECT_NE(error_of([] { load_config({"--no-max-queue"}, {}); }).find("unknown flag"), std::string::npos);
}

TEST(Config, ErrorsNameTheSetting) {
  const std::string dir = test::temp_dir("a3d-config");
  std::ofstream(dir + "/bad.json") << R"({"max_qeue": 7})";
  EXPECT_NE(error_of([&] { load_config({"--config", dir + "/bad.json"}, {}); }).find("'max_qeue'"),
            std::string::npos);
  std::ofstream(dir + "/type.json") << R"({"max_queue": "seven"})";
  EXPECT_NE(error_of([&] { load_config({"--config", dir + "/type.json"}, {}); }).find("expected an integer"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_config({}, {{"A3D_MAX_QUEUE", "lots"}}); }).find("A3D_MAX_QUEUE"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_config({"--listen", "nowhere"}, {}); }).find("listen"), std::string::npos);
  EXPECT_NE(error_of([&] { load_config({"--tls-cert-file", dir + "/bad.json"}, {}); }).find("together"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_config({"--max-views"}, {}); }).find("needs a value"), std::string::npos);
  EXPECT_NE(error_of([&] { load_config({"--interrupted-policy", "retry"}, {}); }).find("interrupted_policy"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_config({"--render-host-small-triangles", "-2"}, {}); })
                .find("render_host_small_triangles"),
            std::string::npos);
  EXPECT_EQ(load_config({"--render-host-small-triangles", "0"}, {}).render_host_small_triangles, 0);
  EXPECT_EQ(load_config({}, {}).render_host_small_triangles, -1);
}

TEST(Auth, ScopesAndTokens) {
  const Authorizer auth = Authorizer::from_config("", "reader-000001=read; runner-000002=run;admin-0000003=admin");
  using O = AuthDecision::Outcome;
  EXPECT_TRUE(auth.enabled());
  EXPECT_EQ(auth.check("", Scope::kRead).outcome, O::kUnauthenticated);
  EXPECT_EQ(auth.check("Basic abc", Scope::kRead).outcome, O::kUnauthenticated);
  EXPECT_EQ(auth.check("Bearer reader-000009", Scope::kRead).outcome, O::kUnauthenticated);
  EXPECT_EQ(auth.check("Bearer reader-000001", Scope::kRead).outcome, O::kAllowed);
  EXPECT_EQ(auth.check("Bearer reader-000001", Scope::kRun).outcome, O::kPermissionDenied);
  EXPECT_EQ(auth.check("Bearer runner-000002", Scope::kRead).outcome, O::kAllowed);
  EXPECT_EQ(auth.check("Bearer admin-0000003", Scope::kRun).outcome, O::kAllowed);
  EXPECT_FALSE(Authorizer().enabled());
  EXPECT_EQ(Authorizer().check("", Scope::kAdmin).outcome, O::kAllowed);
  EXPECT_NE(error_of([] { Authorizer::from_config("", "short=read"); }).find("at least 8"), std::string::npos);
  EXPECT_NE(error_of([] { Authorizer::from_config("", "longenough=write"); }).find("'write'"), std::string::npos);
}

TEST(Metrics, PrometheusText) {
  Metrics m;
  m.describe("a3d_x_total", Metrics::Type::kCounter, "things");
  m.increment("a3d_x_total", {{"kind", "a\"b"}});
  m.increment("a3d_x_total", {{"kind", "a\"b"}}, 2);
  m.observe("a3d_lat_seconds", {{"m", "x"}}, 0.02);
  const std::string text = m.render();
  EXPECT_NE(text.find("# TYPE a3d_x_total counter"), std::string::npos);
  EXPECT_NE(text.find("a3d_x_total{kind=\"a\\\"b\"} 3"), std::string::npos) << text;
  EXPECT_NE(text.find("a3d_lat_seconds_bucket{m=\"x\",le=\"0.05\"} 1"), std::string::npos) << text;
  EXPECT_NE(text.find("a3d_lat_seconds_bucket{m=\"x\",le=\"0.01\"} 0"), std::string::npos);
  EXPECT_NE(text.find("a3d_lat_seconds_count{m=\"x\"} 1"), std::string::npos);
}

TEST(JobStore, PersistsJobsEventsAndResultsAndExpires) {
  const std::string dir = test::temp_dir("a3d-store");
  {
    SqliteJobStore store(dir);
    for (int i = 0; i < 3; ++i) {
      StoredJob job;
      job.info.set_id("job" + std::to_string(i));
      job.info.set_state(articulate3d::v1::JOB_STATE_RUNNING);
      job.info.set_created_unix_ms(1000 + i);
      job.request.mutable_diagnostic()->set_steps(i + 1);
      job.request_digest = "d" + std::to_string(i);
      store.insert(job);
      for (int s = 1; s <= 3; ++s) {
        articulate3d::v1::JobEvent e;
        e.set_job_id(job.info.id());
        e.set_sequence(s);
        e.mutable_progress()->set_step(s);
        store.append_event(e);
      }
    }
    auto info = store.load("job1")->info;
    info.set_state(articulate3d::v1::JOB_STATE_SUCCEEDED);
    info.set_finished_unix_ms(5000);
    store.write_result("job1", "result-bytes");
    store.update(info);
  }
  SqliteJobStore store(dir);  // reopened: everything survived
  EXPECT_EQ(store.load("job1")->info.state(), articulate3d::v1::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(store.load("job2")->request.diagnostic().steps(), 3);
  EXPECT_EQ(store.events("job0", 1).size(), 2u);
  EXPECT_EQ(store.events("job0", 1).front().sequence(), 2);
  EXPECT_EQ(*store.read_result("job1"), "result-bytes");
  EXPECT_EQ(store.unfinished().size(), 2u);
  EXPECT_EQ(store.list({articulate3d::v1::JOB_STATE_SUCCEEDED}, 10, 0).size(), 1u);
  EXPECT_EQ(store.list({}, 2, 0).front().id(), "job2");  // newest first
  EXPECT_EQ(store.expire(/*finished_before_ms=*/4000, 10), 0);
  EXPECT_EQ(store.expire(/*finished_before_ms=*/6000, 10), 1);
  EXPECT_FALSE(store.load("job1"));
  EXPECT_FALSE(store.read_result("job1"));
  EXPECT_TRUE(store.events("job1", 0).empty());
}

TEST(ErrorMap, EveryCodeHasAGrpcStatus) {
  EXPECT_EQ(to_grpc_code(ErrorCode::kInvalidArgument), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(to_grpc_code(ErrorCode::kResourceExhausted), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(to_grpc_code(ErrorCode::kUnavailable), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(to_grpc_code(ErrorCode::kAlreadyExists), grpc::StatusCode::ALREADY_EXISTS);
  for (ErrorCode c : {ErrorCode::kInvalidArgument, ErrorCode::kNotFound, ErrorCode::kFailedPrecondition,
                      ErrorCode::kAlreadyExists, ErrorCode::kResourceExhausted, ErrorCode::kCancelled, ErrorCode::kDeadlineExceeded,
                      ErrorCode::kUnavailable, ErrorCode::kInternal})
    EXPECT_EQ(from_grpc_code(to_grpc_code(c)), c);
  const auto job_error = to_job_error(Error(ErrorCode::kNotFound, "joint 'x' missing"));
  EXPECT_EQ(to_grpc_status(job_error).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(to_grpc_status(job_error).error_message(), "joint 'x' missing");
}

TEST(AssetStore, PutIsContentAddressedAndSkipsStoredBytes) {
  const std::string dir = test::temp_dir("a3d-assets");
  AssetStore store(dir);
  bool present = true;
  const std::string digest = store.put("glTF-bytes-1", &present);
  EXPECT_FALSE(present);
  EXPECT_EQ(digest, sha256_hex("glTF-bytes-1"));
  EXPECT_TRUE(store.contains(digest));
  const auto written = std::filesystem::last_write_time(dir + "/" + digest);
  EXPECT_EQ(store.put("glTF-bytes-1", &present), digest);
  EXPECT_TRUE(present);
  EXPECT_EQ(std::filesystem::last_write_time(dir + "/" + digest), written);  // not rewritten
  EXPECT_EQ(store.get(digest), "glTF-bytes-1");
  // No temporary upload files are left behind.
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) files += entry.is_regular_file();
  EXPECT_EQ(files, 1);
}

// Every public stage is registered in every server, whatever it was built or started with; one
// whose device or model is missing says why through its status. Only config can drop a stage.
TEST(StageRegistry, EveryStageIsRegisteredAndOnlyDiagnosticsDependOnConfig) {
  AssetStore store(test::temp_dir("a3d-registry"));
  for (const bool diagnostics : {false, true}) {
    ServerConfig config;
    config.diagnostics = diagnostics;
    StageEnvironment environment;
    environment.config = &config;
    environment.assets = &store;
    environment.resident = std::make_shared<Resident>();  // no renderer, no model
    environment.resident->renderer_detail = "no Vulkan device (test)";
    environment.resident->mvdream_info.detail = "no model directory (test)";
    const StageRegistry registry = make_stage_registry(environment);
    for (const StageDescriptor& d : public_stages()) {
      const Stage* stage = registry.find(d.kind);
      if (d.kind == pb::JOB_KIND_DIAGNOSTIC) {
        EXPECT_EQ(stage != nullptr, diagnostics);
        EXPECT_FALSE(std::string(d.missing_detail).empty());
        continue;
      }
      ASSERT_NE(stage, nullptr) << d.name;
      EXPECT_EQ(stage->name(), d.name);
      const StageStatus status = stage->status();
      // Only the solver needs neither the renderer nor a model.
      EXPECT_EQ(status.serving, d.kind == pb::JOB_KIND_SOLVE_POSE) << d.name;
      EXPECT_FALSE(status.detail.empty()) << d.name;
    }
  }
}

TEST(Validation, MorePromptsAreCountedAndEachChecked) {
  ServerConfig config;
  config.max_more_prompts = 3;
  google::protobuf::RepeatedPtrField<std::string> prompts;
  for (int i = 0; i < 3; ++i) *prompts.Add() = "a dog sitting";
  validate_prompt_list(prompts, "more_prompts", config);  // at the limit: accepted
  *prompts.Add() = "a dog lying";
  EXPECT_NE(error_of([&] { validate_prompt_list(prompts, "more_prompts", config); })
                .find("more_prompts has 4 prompts, over the limit of 3 (max_more_prompts)"),
            std::string::npos);
  prompts.RemoveLast();
  *prompts.Mutable(1) = " ";
  EXPECT_NE(error_of([&] { validate_prompt_list(prompts, "more_prompts", config); }).find("more_prompts[1] is empty"),
            std::string::npos);
}

TEST(Validation, JobOptionsTimeoutAndIds) {
  ServerConfig config;
  articulate3d::v1::JobOptions options;
  options.set_timeout_s(std::numeric_limits<double>::infinity());
  EXPECT_NE(error_of([&] { validate_job_options(options, config); }).find("timeout_s inf is outside [0, 86400]"),
            std::string::npos);
  options.set_timeout_s(86400);
  validate_job_options(options, config);
  options.set_job_id(std::string(5000, 'x'));
  const std::string message = error_of([&] { validate_job_options(options, config); });
  EXPECT_NE(message.find("must be 1..64 characters"), std::string::npos);
  EXPECT_LT(message.size(), 200u);
}

TEST(ImageCodec, ClientImagesAreCheckedAgainstTheirHeaders) {
  articulate3d::v1::Image image;
  image.set_format(articulate3d::v1::Image::FORMAT_U8);
  image.set_width(4);
  image.set_height(2);
  image.set_channels(3);
  image.set_data(std::string(4 * 2 * 3, '\x7f'));
  const cv::Mat mat = decode_u8_image(image, "images[0]", 4, 2);
  EXPECT_EQ(mat.cols, 4);
  EXPECT_EQ(mat.channels(), 3);
  EXPECT_EQ(mat.at<cv::Vec3b>(1, 3)[2], 0x7f);
  EXPECT_NE(error_of([&] { decode_u8_image(image, "images[0]", 8, 8); }).find("images[0] is 4x2, the views are 8x8"),
            std::string::npos);
  image.set_data("short");
  EXPECT_NE(error_of([&] { decode_u8_image(image, "images[1]"); }).find("images[1] has 5 bytes"), std::string::npos);
  image.set_format(articulate3d::v1::Image::FORMAT_PNG);
  EXPECT_NE(error_of([&] { decode_u8_image(image, "images[2]"); }).find("images[2] is not a readable PNG"),
            std::string::npos);
  // A PNG's size is read from its header: one that declares 12000² is refused before decoding
  // (the rest of it is not even image data, which a decoder would report instead).
  std::string bomb("\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR", 16);
  for (uint32_t side : {12000u, 12000u})
    for (int shift : {24, 16, 8, 0}) bomb += static_cast<char>((side >> shift) & 0xff);
  bomb += std::string(100, '\0');
  image.set_data(bomb);
  EXPECT_NE(error_of([&] { decode_u8_image(image, "images[3]", 256, 256); })
                .find("images[3] is 12000x12000 (PNG header), the views are 256x256"),
            std::string::npos);
  EXPECT_NE(error_of([&] { decode_u8_image(image, "images[4]"); }).find("outside [1, 8192] per side"),
            std::string::npos);
  // A JPEG sent as FORMAT_PNG is not decoded either.
  image.set_data(std::string("\xff\xd8\xff\xe0", 4) + std::string(100, '\0'));
  EXPECT_NE(error_of([&] { decode_u8_image(image, "images[5]"); }).find("images[5] is not a readable PNG"),
            std::string::npos);
  // And back to the raw wire form.
  const articulate3d::v1::Image raw = to_image(mat, articulate3d::v1::Image::FORMAT_U8);
  EXPECT_EQ(raw.data().size(), 24u);
}

// The parsed-asset cache is bounded by the memory its assets hold, not by their count.
TEST(ParsedAssetCache, IsBoundedInBytes) {
  const std::string dir = test::temp_dir("a3d-cache");
  AssetStore store(dir);
  auto input = [&](const char* file) {
    const std::vector<unsigned char> bytes = test::read_file(test::shared_path(std::string("assets/khronos/") + file));
    articulate3d::v1::AssetInput in;
    in.set_sha256(store.put(std::string(bytes.begin(), bytes.end())));
    in.set_filename(file);
    return in;
  };
  const auto fox = input("Fox.glb"), cesium = input("CesiumMan.glb"), figure = input("RiggedFigure.glb");
  ParsedAssetCache probe;
  probe.get(cesium, store, 48 << 20);
  const int64_t cesium_bytes = probe.bytes();
  ASSERT_GT(cesium_bytes, 490956);  // at least its source; its texture decodes to more

  ParsedAssetCache cache;
  cache.configure(cesium_bytes + 1, 64 << 20);
  const auto first = cache.get(fox, store, 48 << 20);
  EXPECT_EQ(cache.get(fox, store, 48 << 20), first);  // a hit: the same parsed asset
  cache.get(figure, store, 48 << 20);
  EXPECT_EQ(cache.entries(), 2u);
  cache.get(cesium, store, 48 << 20);  // alone it fits the budget: the others make room
  EXPECT_EQ(cache.entries(), 1u);
  EXPECT_EQ(cache.bytes(), cesium_bytes);
  EXPECT_NE(cache.get(fox, store, 48 << 20), first);  // evicted, parsed again

  ParsedAssetCache tiny;
  tiny.configure(1000, 64 << 20);  // smaller than any asset: nothing is kept
  tiny.get(fox, store, 48 << 20);
  EXPECT_EQ(tiny.entries(), 0u);
  EXPECT_EQ(tiny.bytes(), 0);
}

}  // namespace
}  // namespace a3d::server
