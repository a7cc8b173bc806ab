// The stages built on the model rooms through a real server on loopback: Render's persistence
// (view images stored once, in the result), DetectKeypoints on rendered targets, Generate on the
// tiny random-weight model of the goldens (mechanics only: events per DDIM step, previews,
// cancellation freeing the slot) and Articulate in clip mode (the posed GLB and its metrics).
#include <csignal>
#include <set>

#include <gtest/gtest.h>

#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "server_process.h"
#include "stream_helpers.h"
#include "support/test_support.h"

namespace a3d::test {
namespace {

std::string fox_bytes() {
  const std::vector<unsigned char> file = read_file(shared_path("assets/khronos/Fox.glb"));
  return std::string(file.begin(), file.end());
}

pb::AssetInput fox() {
  pb::AssetInput asset;
  asset.set_data(fox_bytes());
  asset.set_filename("Fox.glb");
  return asset;
}

std::unique_ptr<ServerProcess> start_server(std::vector<std::string> args = {},
                                            std::string dir = "") {
  if (dir.empty()) dir = temp_dir("a3d-models");
  args.push_back("--diagnostics");
  auto server = std::make_unique<ServerProcess>(dir, args);
  EXPECT_TRUE(server->start()) << server->log();
  return server;
}

template <typename Call>
StreamOutcome run_call(Call&& call, int deadline_s = 120) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
  auto reader = call(context);
  return drain_stream(context, reader);
}

StreamOutcome render(pb::Articulate3D::Stub& stub, int views, int size, const std::string& id = "") {
  pb::RenderRequest r;
  *r.mutable_asset() = fox();
  r.mutable_views()->set_views(views);
  r.mutable_views()->set_size(size);
  r.set_surface(true);
  r.mutable_options()->set_job_id(id);
  return run_call([&](grpc::ClientContext& c) { return stub.Render(&c, r); });
}

std::vector<pb::RenderedView> views_of(const StreamOutcome& out) {
  std::vector<pb::RenderedView> views;
  for (const auto& e : out.events)
    if (e.has_view()) views.push_back(e.view());
  return views;
}

// How a posed GLB from the server differs from the Fox it was given, both in their rest pose
// (the posed GLB bakes the solved pose into its nodes).
struct PoseChange {
  size_t joints = 0, rest_joints = 0, vertices = 0, rest_vertices = 0;
  double max_vertex_move = 0, rest_diagonal = 0;
};

PoseChange change_from_fox_rest(const std::string& glb) {
  const asset::Asset posed = asset::load_asset_bytes(
      {reinterpret_cast<const uint8_t*>(glb.data()), glb.size()}, "posed.glb");
  const std::string bytes = fox_bytes();
  const asset::Asset rest = asset::load_asset_bytes(
      {reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()}, "Fox.glb");
  const auto posed_vertices = asset::posed_vertices(posed, asset::rest_pose(posed.tree));
  const auto rest_vertices = asset::posed_vertices(rest, asset::rest_pose(rest.tree));
  PoseChange c;
  c.joints = posed.skeleton.joints.size();
  c.rest_joints = rest.skeleton.joints.size();
  c.vertices = posed_vertices.size();
  c.rest_vertices = rest_vertices.size();
  c.rest_diagonal = asset::bounds(rest_vertices).diagonal();
  for (size_t i = 0; i < std::min(posed_vertices.size(), rest_vertices.size()); ++i)
    c.max_vertex_move = std::max(c.max_vertex_move, static_cast<double>((posed_vertices[i] - rest_vertices[i]).norm()));
  return c;
}

pb::JobResult fetch_result(pb::Articulate3D::Stub& stub, const std::string& id) {
  grpc::ClientContext context;
  pb::GetResultRequest request;
  request.set_job_id(id);
  auto reader = stub.GetResult(&context, request);
  std::string bytes;
  pb::ResultChunk chunk;
  while (reader->Read(&chunk)) bytes += chunk.data();
  EXPECT_TRUE(reader->Finish().ok());
  pb::JobResult result;
  EXPECT_TRUE(result.ParseFromString(bytes));
  return result;
}

TEST(ModelStages, RenderStoresViewImagesOnceInTheResult) {
  const std::string dir = temp_dir("a3d-render-store");
  auto server = start_server({}, dir);
  auto stub = server->stub();
  StreamOutcome out = render(*stub, 3, 32, "render-once");
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  const auto live = views_of(out);
  ASSERT_EQ(live.size(), 3u);
  for (const auto& v : live) EXPECT_EQ(v.color().data().size(), 32u * 32 * 4);
  for (const auto& e : out.events)
    if (e.has_view()) EXPECT_TRUE(e.payload_in_result());

  // After a restart the durable log replays the views' headers; the images are in the result.
  server->signal(SIGTERM);
  ASSERT_EQ(server->wait_exit(), 0) << server->log();
  auto restarted = start_server({}, dir);
  auto stub2 = restarted->stub();
  pb::WatchJobRequest watch;
  watch.set_job_id("render-once");
  StreamOutcome replay = run_call([&](grpc::ClientContext& c) { return stub2->WatchJob(&c, watch); });
  ASSERT_TRUE(replay.status.ok()) << replay.status.error_message();
  ASSERT_EQ(replay.events.size(), out.events.size());
  const auto headers = views_of(replay);
  ASSERT_EQ(headers.size(), 3u);
  for (size_t v = 0; v < headers.size(); ++v) {
    EXPECT_EQ(headers[v].index(), static_cast<int>(v));
    EXPECT_EQ(headers[v].color().width(), 32);
    EXPECT_TRUE(headers[v].color().data().empty());
    EXPECT_EQ(headers[v].world_to_camera().m_size(), 16);
  }
  const pb::JobResult result = fetch_result(*stub2, "render-once");
  ASSERT_EQ(result.render().views_size(), 3);
  for (int v = 0; v < 3; ++v)
    EXPECT_EQ(result.render().views(v).color().data(), live[static_cast<size_t>(v)].color().data());
}

TEST(ModelStages, DetectKeypointsMatchesRenderedTargetsAndFeedsSolvePose) {
  auto server = start_server();
  auto stub = server->stub();
  constexpr int kSize = 128;
  StreamOutcome rendered = render(*stub, 2, kSize);
  ASSERT_TRUE(rendered.status.ok()) << rendered.status.error_message();
  const auto views = views_of(rendered);
  ASSERT_EQ(views.size(), 2u);

  // The targets are the rest renders themselves: every match must land on its own surface point.
  pb::DetectKeypointsRequest request;
  *request.mutable_asset() = fox();
  request.mutable_views()->set_views(2);
  request.mutable_views()->set_size(kSize);
  request.set_method("classical");
  for (const auto& v : views) *request.add_images() = v.color();
  StreamOutcome out = run_call([&](grpc::ClientContext& c) { return stub->DetectKeypoints(&c, request); });
  ASSERT_TRUE(out.status.ok()) << out.status.error_message() << server->log();
  expect_gap_free(out.events, 1);
  std::vector<int> streamed;
  for (const auto& e : out.events)
    if (e.has_keypoints()) streamed.push_back(e.keypoints().view());
  EXPECT_EQ(streamed, (std::vector<int>{0, 1}));
  const pb::DetectKeypointsResult& result = out.events.back().result().keypoints();
  EXPECT_EQ(result.method(), "classical");
  EXPECT_NE(result.reason().find("requested"), std::string::npos) << result.reason();
  ASSERT_EQ(result.correspondences_size(), 2);
  int matches = 0, on_own_triangle = 0;
  for (const auto& view : result.correspondences()) {
    const auto* tri = reinterpret_cast<const uint32_t*>(views[static_cast<size_t>(view.view())].triangle_id().data().data());
    for (const auto& m : view.matches()) {
      ++matches;
      const int x = static_cast<int>(m.u()), y = static_cast<int>(m.v());
      ASSERT_TRUE(x >= 0 && x < kSize && y >= 0 && y < kSize) << m.u() << "," << m.v();
      on_own_triangle += tri[y * kSize + x] == m.point().triangle();
    }
  }
  ASSERT_GT(matches, 10);
  EXPECT_GT(on_own_triangle, matches * 6 / 10) << on_own_triangle << " of " << matches;

  // The result is SolvePose's input as it is: identical targets keep the rest pose.
  pb::SolvePoseRequest solve;
  *solve.mutable_asset() = fox();
  *solve.mutable_views() = request.views();
  *solve.mutable_correspondences() = result.correspondences();
  solve.set_max_iterations(10);
  StreamOutcome solved = run_call([&](grpc::ClientContext& c) { return stub->SolvePose(&c, solve); });
  ASSERT_TRUE(solved.status.ok()) << solved.status.error_message();
  EXPECT_LT(solved.events.back().result().solve().metrics().at("after_mean_px"), 2.0);

  // Bad requests name the problem before anything runs.
  pb::DetectKeypointsRequest missing = request;
  missing.mutable_images()->RemoveLast();
  StreamOutcome refused = run_call([&](grpc::ClientContext& c) { return stub->DetectKeypoints(&c, missing); });
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(refused.status.error_message().find("1 target images for 2 views"), std::string::npos)
      << refused.status.error_message();
  pb::DetectKeypointsRequest unloaded = request;
  unloaded.set_method("superanimal");
  StreamOutcome precondition = run_call([&](grpc::ClientContext& c) { return stub->DetectKeypoints(&c, unloaded); });
  EXPECT_EQ(precondition.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION)
      << precondition.status.error_message();
  pb::DetectKeypointsRequest wrong_size = request;
  wrong_size.mutable_images(0)->set_width(64);
  StreamOutcome size = run_call([&](grpc::ClientContext& c) { return stub->DetectKeypoints(&c, wrong_size); });
  EXPECT_EQ(size.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(size.status.error_message().find("images[0]"), std::string::npos) << size.status.error_message();
}

pb::GenerateRequest tiny_generate(int views, int steps, int preview_every) {
  pb::GenerateRequest r;
  *r.mutable_asset() = fox();
  r.set_source_prompt("a fox standing");
  r.set_target_prompt("a fox sitting");
  r.mutable_views()->set_views(views);
  r.set_steps(steps);
  r.set_preview_every(preview_every);
  return r;
}

std::vector<std::string> tiny_model_args() {
  return {"--model-dir", shared_path("goldens/tiny"), "--model-precision", "f32"};
}

TEST(ModelStages, GenerateStreamsOneEventPerDdimStepOnTheResidentModel) {
  auto server = start_server(tiny_model_args());
  auto stub = server->stub();
  grpc::ClientContext info_context;
  pb::ServerInfo info;
  ASSERT_TRUE(stub->GetServerInfo(&info_context, {}, &info).ok());
  ASSERT_EQ(info.models_size(), 1);
  EXPECT_TRUE(info.models(0).loaded()) << info.models(0).detail();
  EXPECT_EQ(info.models(0).precision(), "f32");
  EXPECT_NE(info.models(0).config_json().find("\"unet\""), std::string::npos);
  for (const auto& s : info.stages())
    if (s.name() == "generate") EXPECT_TRUE(s.serving()) << s.detail();

  constexpr int kSteps = 4;
  StreamOutcome out = run_call([&](grpc::ClientContext& c) {
    return stub->Generate(&c, tiny_generate(2, kSteps, 2));
  });
  ASSERT_TRUE(out.status.ok()) << out.status.error_message() << server->log();
  expect_gap_free(out.events, 1);
  std::map<std::string, std::vector<int>> steps;  // phase → steps in arrival order
  double last_elapsed = 0;
  int previews = 0;
  for (const auto& e : out.events) {
    if (!e.has_progress() || e.progress().stage() != "rsactrl") continue;
    const pb::Progress& p = e.progress();
    steps[p.phase()].push_back(p.step());
    EXPECT_GT(p.total(), 0);
    EXPECT_GE(p.elapsed_s(), last_elapsed);
    last_elapsed = p.elapsed_s();
    if (p.has_preview()) {
      ++previews;
      EXPECT_EQ(p.phase(), "articulation");
      EXPECT_EQ(p.step() % 2, 0);
      EXPECT_EQ(p.preview().channels(), 3);
      EXPECT_EQ(p.preview().width(), 2 * p.preview().height());  // both views side by side
    }
  }
  ASSERT_TRUE(steps.count("inversion") && steps.count("articulation"));
  for (auto& [phase, list] : steps)
    for (size_t i = 0; i < list.size(); ++i) EXPECT_EQ(list[i], static_cast<int>(i) + 1) << phase;
  EXPECT_EQ(steps["articulation"].size(), static_cast<size_t>(kSteps));
  EXPECT_EQ(previews, kSteps / 2);
  const pb::GenerateResult& result = out.events.back().result().generate();
  ASSERT_EQ(result.target_views_size(), 2);
  EXPECT_EQ(result.target_views(0).width(), 128);  // the tiny model: 16² latents × 8
  EXPECT_EQ(result.target_views(0).data().size(), 128u * 128 * 3);
  EXPECT_EQ(result.source_views_size(), 2);
  EXPECT_EQ(result.metrics().at("steps"), kSteps);

  // The model fixes the view size; another one is refused with the reason.
  pb::GenerateRequest wrong = tiny_generate(2, kSteps, 0);
  wrong.mutable_views()->set_size(256);
  StreamOutcome refused = run_call([&](grpc::ClientContext& c) { return stub->Generate(&c, wrong); });
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(refused.status.error_message().find("128 px"), std::string::npos) << refused.status.error_message();
}

TEST(ModelStages, CancelledGenerationFreesItsSlotWithinAStep) {
  auto server = start_server(tiny_model_args());
  auto stub = server->stub();
  pb::GenerateRequest request = tiny_generate(2, 200, 0);
  request.mutable_options()->set_job_id("long-generation");
  request.mutable_options()->set_keep_running_on_disconnect(true);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto reader = stub->Generate(&context, request);
  pb::JobEvent event;
  int progress_before_cancel = 0;
  while (reader->Read(&event))
    if (event.has_progress() && event.progress().stage() == "rsactrl" && ++progress_before_cancel == 2) break;
  ASSERT_EQ(progress_before_cancel, 2);
  const auto cancelled_at = std::chrono::steady_clock::now();
  grpc::ClientContext cancel_context;
  pb::CancelJobRequest cancel;
  cancel.set_job_id("long-generation");
  pb::Job job;
  ASSERT_TRUE(stub->CancelJob(&cancel_context, cancel, &job).ok());
  int steps_after_cancel = 0;
  pb::JobState final_state = pb::JOB_STATE_UNSPECIFIED;
  while (reader->Read(&event)) {
    if (event.has_progress() && event.progress().stage() == "rsactrl") ++steps_after_cancel;
    if (event.has_state()) final_state = event.state().state();
  }
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::CANCELLED);
  EXPECT_EQ(final_state, pb::JOB_STATE_CANCELLED);
  EXPECT_LE(steps_after_cancel, 1);  // the step in flight may still report, no further one

  // The one heavy slot is free again: a heavy job starts at once.
  pb::DiagnosticRequest next;
  next.set_steps(1);
  next.set_step_ms(1);
  next.set_heavy(true);
  StreamOutcome after = run_call([&](grpc::ClientContext& c) { return stub->RunDiagnostic(&c, next); }, 30);
  ASSERT_TRUE(after.status.ok()) << after.status.error_message();
  EXPECT_LT(std::chrono::steady_clock::now() - cancelled_at, std::chrono::seconds(20));
}

TEST(ModelStages, ArticulateToAClipFrameReturnsAPosedGlbAndMetrics) {
  auto server = start_server();
  auto stub = server->stub();
  pb::ArticulateRequest request;
  *request.mutable_asset() = fox();
  request.mutable_views()->set_views(4);
  request.mutable_views()->set_size(128);
  request.set_target_clip("Walk");
  request.set_target_time(0.4f);
  request.set_keypoint_method("classical");
  StreamOutcome out = run_call([&](grpc::ClientContext& c) { return stub->Articulate(&c, request); }, 300);
  ASSERT_TRUE(out.status.ok()) << out.status.error_message() << server->log();
  expect_gap_free(out.events, 1);
  std::vector<std::string> stages;
  for (const auto& e : out.events)
    if (e.has_progress() && (stages.empty() || stages.back() != e.progress().stage()))
      stages.push_back(e.progress().stage());
  EXPECT_EQ(stages, (std::vector<std::string>{"render", "keypoints", "solve", "refine", "save"}));
  // Progress.eta_s is the job's ETA (the plan over every stage), the same number as the metric.
  int with_eta = 0;
  for (const auto& e : out.events) {
    if (!e.has_progress() || !e.progress().metrics().count("job_eta_s")) continue;
    EXPECT_EQ(e.progress().eta_s(), e.progress().metrics().at("job_eta_s"));
    with_eta += e.progress().eta_s() >= 0;
  }
  EXPECT_GT(with_eta, 0);

  const pb::JobEvent& last = out.events.back();
  pb::JobResult full = last.has_result() ? last.result() : fetch_result(*stub, last.job_id());
  const pb::ArticulateResult& result = full.articulate();
  EXPECT_EQ(result.keypoint_method(), "classical");
  EXPECT_EQ(result.rotations_size(), 24);
  EXPECT_EQ(result.target_views_size(), 4);
  EXPECT_EQ(result.contact_sheet().format(), pb::Image::FORMAT_PNG);
  EXPECT_GT(result.metrics().at("pairs"), 0);
  EXPECT_EQ(result.metrics().at("inversion_reused"), 0);
  EXPECT_GT(result.metrics().at("rest_mpjpe_percent"), 0);
  EXPECT_TRUE(result.metrics().count("mpjpe_percent"));

  // The posed GLB loads as the same rig, and its pose is not the rest pose.
  const PoseChange change = change_from_fox_rest(result.posed_glb());
  ASSERT_EQ(change.joints, change.rest_joints);
  ASSERT_EQ(change.vertices, change.rest_vertices);
  EXPECT_GT(change.max_vertex_move, 1e-3 * change.rest_diagonal);

  // Without targets the request needs text mode, which says why it cannot run here.
  pb::ArticulateRequest text = request;
  text.clear_target_clip();
  text.set_prompt("a fox sitting");
  StreamOutcome refused = run_call([&](grpc::ClientContext& c) { return stub->Articulate(&c, text); });
  EXPECT_NE(refused.status.error_code(), grpc::StatusCode::OK);
  EXPECT_NE(refused.status.error_message().find("text mode"), std::string::npos) << refused.status.error_message();
  pb::ArticulateRequest unknown = request;
  unknown.set_target_clip("Dance");
  StreamOutcome no_clip = run_call([&](grpc::ClientContext& c) { return stub->Articulate(&c, unknown); });
  EXPECT_EQ(no_clip.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(no_clip.status.error_message().find("Survey"), std::string::npos) << no_clip.status.error_message();
}

// Text mode on the tiny random-weight model: the generated targets are noise-like, so this checks
// the job's mechanics (events, result, inversion reuse, cancellation), not pose quality.
TEST(ModelStages, ArticulateTextModeReusesTheInversionAndCancels) {
  auto server = start_server(tiny_model_args());
  auto stub = server->stub();
  pb::ArticulateRequest request;
  *request.mutable_asset() = fox();
  request.set_prompt("a fox sitting");
  request.set_source_prompt("a fox standing");
  request.mutable_views()->set_views(2);
  request.set_steps(3);
  request.set_keypoint_method("features");
  StreamOutcome first = run_call([&](grpc::ClientContext& c) { return stub->Articulate(&c, request); }, 300);
  ASSERT_TRUE(first.status.ok()) << first.status.error_message() << server->log();
  expect_gap_free(first.events, 1);
  EXPECT_EQ(first.events.front().state().state(), pb::JOB_STATE_QUEUED);
  std::set<std::string> stages;
  for (const auto& e : first.events)
    if (e.has_progress()) stages.insert(e.progress().stage());
  for (const char* stage : {"inversion", "articulation", "keypoints", "solve", "save"})
    EXPECT_TRUE(stages.count(stage)) << stage;
  const pb::JobEvent& last = first.events.back();
  const pb::JobResult full = last.has_result() ? last.result() : fetch_result(*stub, last.job_id());
  const pb::ArticulateResult& result = full.articulate();
  EXPECT_EQ(result.metrics().at("inversion_reused"), 0);
  EXPECT_EQ(result.prompt(), "a fox sitting");
  EXPECT_EQ(result.target_views_size(), 2);
  const PoseChange change = change_from_fox_rest(result.posed_glb());
  ASSERT_EQ(change.vertices, change.rest_vertices);
  EXPECT_GT(change.max_vertex_move, 1e-4 * change.rest_diagonal);

  // Two more prompts on the same asset in one job: no inversion runs, one result per prompt.
  pb::ArticulateRequest more = request;
  more.set_prompt("a fox jumping");
  more.add_more_prompts("a fox lying down");
  StreamOutcome second = run_call([&](grpc::ClientContext& c) { return stub->Articulate(&c, more); }, 300);
  ASSERT_TRUE(second.status.ok()) << second.status.error_message();
  // The plan still reports its inversion stage, once, as reused: no inversion step runs.
  int inversion_events = 0;
  for (const auto& e : second.events)
    if (e.has_progress() && e.progress().stage() == "inversion") {
      ++inversion_events;
      EXPECT_NE(e.progress().message().find("reused"), std::string::npos) << e.progress().message();
    }
  EXPECT_EQ(inversion_events, 1);
  const pb::JobEvent& end = second.events.back();
  const pb::JobResult both = end.has_result() ? end.result() : fetch_result(*stub, end.job_id());
  EXPECT_EQ(both.articulate().metrics().at("inversion_reused"), 1);
  ASSERT_EQ(both.articulate().more_size(), 1);
  EXPECT_EQ(both.articulate().more(0).prompt(), "a fox lying down");
  EXPECT_EQ(both.articulate().more(0).metrics().at("inversion_reused"), 1);
  EXPECT_FALSE(both.articulate().animated_glb().empty());

  // Cancelling mid-job ends it CANCELLED.
  pb::ArticulateRequest slow = request;
  slow.set_prompt("a fox running");
  slow.set_steps(200);
  slow.set_source_prompt("a red fox");  // another source prompt: a fresh inversion to interrupt
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto reader = stub->Articulate(&context, slow);
  StreamOutcome cancelled = drain_stream(context, reader, 6);
  EXPECT_EQ(cancelled.status.error_code(), grpc::StatusCode::CANCELLED);
  const std::string id = cancelled.initial_metadata["a3d-job-id"];
  ASSERT_FALSE(id.empty());
  EXPECT_TRUE(eventually([&] {
    grpc::ClientContext c;
    pb::GetJobRequest get;
    get.set_job_id(id);
    pb::Job job;
    return stub->GetJob(&c, get, &job).ok() && job.state() == pb::JOB_STATE_CANCELLED;
  }, std::chrono::seconds(20)));
}

}  // namespace
}  // namespace a3d::test
