// The small interface behind which every stage (render, generate, keypoints, solve, articulate)
// plugs into the server. A stage validates a request before it is queued and runs it on a worker
// thread, reporting progress and partial outputs through its JobContext and checking the context's
// cancellation token at every step boundary.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "articulate3d/v1/articulate3d.pb.h"
#include "core/progress.h"
#include "core/threads.h"
#include "server/config.h"
#include "server/resident.h"

namespace a3d::server {

namespace pb = articulate3d::v1;

class AssetStore;

class JobContext {
 public:
  virtual ~JobContext() = default;
  virtual const std::string& job_id() const = 0;
  virtual const CancellationToken& token() const = 0;
  // One Progress event in the job's log (and one step on the stage's metrics), optionally with a
  // low-res preview image.
  virtual void progress(const ProgressEvent& event, const pb::Image* preview = nullptr) = 0;
  // A partial output (a rendered view, one view's keypoints), in order, before the result.
  virtual void emit(pb::JobEvent event) = 0;
  // The same for a partial output that the result repeats: watchers get it whole, the durable
  // log keeps only its header (the images are stored once, in the result).
  virtual void emit_result_part(pb::JobEvent event) = 0;
};

// What a stage sees of the server: settings, resident resources and the asset store.
struct StageEnvironment {
  const ServerConfig* config = nullptr;
  ThreadSettings threads;
  AssetStore* assets = nullptr;
  std::shared_ptr<Resident> resident;  // renderer, models, parsed assets (never null)
};

struct StageStatus {
  bool serving = false;
  std::string detail;  // what backs it, or why it is not serving
};

class Stage {
 public:
  virtual ~Stage() = default;
  virtual std::string name() const = 0;  // "render", ..., also its health service suffix
  virtual pb::JobKind kind() const = 0;
  // Heavy requests run in the diffusion worker slots, the others on the light pool.
  virtual bool heavy(const pb::JobRequest& request) const = 0;
  virtual StageStatus status() const = 0;
  // Checks the request against the limits before it is queued; throws a3d::Error
  // (kInvalidArgument) naming the problem.
  virtual void validate(const pb::JobRequest& request) const = 0;
  virtual pb::JobResult run(const pb::JobRequest& request, JobContext& context) = 0;
};

// The stages this server has, by kind. A kind with no stage (diagnostic, when disabled) is reported
// NOT_SERVING and its RPC answers UNAVAILABLE.
class StageRegistry {
 public:
  void add(std::unique_ptr<Stage> stage);
  Stage* find(pb::JobKind kind) const;  // nullptr if this server has no such stage
  std::vector<Stage*> all() const;
  const Resident* resident() const { return resident_.get(); }
  void set_resident(std::shared_ptr<Resident> resident) { resident_ = std::move(resident); }

 private:
  std::map<pb::JobKind, std::unique_ptr<Stage>> stages_;
  std::shared_ptr<Resident> resident_;
};

// Every public stage, with the reason it is absent from the registry for the one stage that
// configuration can leave out (diagnostic); the others are always registered.
struct StageDescriptor {
  pb::JobKind kind;
  const char* name;
  bool heavy;
  const char* missing_detail;  // shown while the stage is not registered; "" for the others
};
const std::vector<StageDescriptor>& public_stages();
const char* stage_name(pb::JobKind kind);

// Registers every stage (the diagnostic one when config 'diagnostics' is on).
StageRegistry make_stage_registry(const StageEnvironment& environment);

// Shared request checks, so that every stage names problems the same way.
void validate_job_options(const pb::JobOptions& options, const ServerConfig& config);
// At most `max_chars` of client text, non-printable bytes as '?': safe to echo in an error (a
// status message travels in metadata, whose size is limited).
std::string printable_prefix(const std::string& text, size_t max_chars = 64);
void validate_asset_input(const pb::AssetInput& asset, const ServerConfig& config);
void validate_view_set(const pb::ViewSet& views, const ServerConfig& config);
void validate_prompt(const std::string& prompt, const char* field, const ServerConfig& config,
                     bool required);
// A list of further prompts: at most max_more_prompts, each like validate_prompt(required).
void validate_prompt_list(const google::protobuf::RepeatedPtrField<std::string>& prompts,
                          const char* field, const ServerConfig& config);
constexpr int kMaxJobIdChars = 64;
bool valid_job_id(const std::string& id);
// Throws kInvalidArgument unless `id` (of a job to look up) is a valid job id: a long or binary
// id is refused before it is echoed into a NOT_FOUND message.
void validate_job_id(const std::string& id, const char* field);

// The glTF/GLB bytes of an asset input (inline or from the asset store).
std::string asset_bytes(const pb::AssetInput& asset, const AssetStore& store);

// The diagnostic stage (diagnostic_stage.cpp).
std::unique_ptr<Stage> make_diagnostic_stage(const StageEnvironment& environment);

}  // namespace a3d::server
