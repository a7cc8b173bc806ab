// Server configuration: one table of settings read from a JSON file, then the environment
// (A3D_<NAME>), then flags (--<name-with-dashes>), later sources overriding earlier ones, and
// validated once at start-up so that a bad value stops the server with a message naming it.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace a3d::server {

struct ServerConfig {
  // Network
  std::string listen = "0.0.0.0:50051";  // host:port; port 0 picks a free one (see port_file)
  std::string metrics_listen;            // host:port of the Prometheus /metrics endpoint, "" = off
  std::string health_listen;             // host:port of a plaintext health-only gRPC port, "" = off
  std::string port_file;                 // if set, the bound gRPC port is written here
  // Storage
  std::string data_dir = "a3d-data";     // job store (SQLite), results, uploaded assets
  // Where job records, events and results live: "" or "sqlite" = SQLite in data_dir (one
  // process); a PostgreSQL connection string (postgresql://host/db) = shared by replicas.
  std::string job_store;
  std::string job_store_password_file;  // PostgreSQL password; "" = PGPASSWORD / PGPASSFILE
  int job_store_connections = 4;        // PostgreSQL connections this replica keeps open
  // Shared store: a running job's lease, renewed every lease_s / 3; a replica silent for longer
  // loses its jobs to the others (requeued or INTERRUPTED by interrupted_policy).
  double lease_s = 10;
  // The model directory (docs/models.md, "The model directory"); "" = no diffusion model.
  std::string model_dir;
  std::string model_precision = "auto";  // f32 | bf16 | auto (resolved at load, see GetServerInfo)
  // Scheduler
  int heavy_slots = 1;        // concurrent heavy jobs (diffusion, articulate)
  int light_workers = 2;      // pool for render / keypoints / solve
  int intra_op_threads = 0;   // libtorch/OpenMP threads per heavy slot; 0 = cores / heavy_slots
  int render_threads = 0;     // lavapipe threads; 0 = all cores
  // RendererConfig::host_small_triangle_centres: triangles covering at most this many pixel
  // centres are rasterised by the host cull; -1 = the renderer's choice (16 on lavapipe, else 0),
  // 0 = none.
  int render_host_small_triangles = -1;
  int solve_threads = 1;      // Ceres threads per solve
  int max_queue = 64;         // queued (not yet running) jobs before RESOURCE_EXHAUSTED
  double drain_grace_s = 30;  // SIGTERM: how long running jobs may finish before interruption
  std::string interrupted_policy = "report";  // after a restart: "report" or "requeue"
  // Limits
  int64_t max_message_bytes = 64LL << 20;
  int64_t max_asset_bytes = 48LL << 20;
  int64_t max_texture_pixels = 64LL << 20;  // decoded texture pixels per asset, summed (RGBA8)
  int64_t asset_cache_bytes = 1LL << 30;    // parsed assets kept for the next jobs, estimated
  int max_prompt_chars = 512;
  int max_more_prompts = 32;  // Articulate text mode: further prompts in one job
  int max_views = 16;
  int max_image_size = 1024;
  int max_steps = 1000;
  double max_timeout_s = 24 * 3600.0;  // largest options.timeout_s accepted
  int64_t inline_result_bytes = 1LL << 20;  // results up to this size ride on the final event
  int result_chunk_bytes = 1 << 20;
  // Retention
  int64_t max_data_bytes = 0;    // quota of data_dir (results, assets, jobs.db); 0 = none
  double asset_grace_s = 3600;   // an unreferenced asset younger than this is never evicted
  double result_ttl_s = 7 * 24 * 3600.0;
  int max_jobs_kept = 10000;
  // Security
  std::string auth_tokens_file;  // lines "TOKEN SCOPE[,SCOPE]"; scopes: read, run, admin
  std::string auth_tokens;       // same, inline: "TOKEN=SCOPE,SCOPE;TOKEN=SCOPE" (env friendly)
  std::string tls_cert_file;
  std::string tls_key_file;
  std::string tls_client_ca_file;  // set = mutual TLS: clients must present a cert it signed
  // Operations
  std::string log_format = "text";  // text | json
  std::string log_level = "info";
  bool reflection = true;
  bool diagnostics = false;  // enables the RunDiagnostic RPC (synthetic jobs for smoke tests)
};

// Parses `args` (argv without the program name) with `env` (the process environment) over the
// defaults; `--config FILE` names the JSON file. Throws a3d::Error (kInvalidArgument) naming the
// offending key, flag or variable.
ServerConfig load_config(const std::vector<std::string>& args,
                         const std::map<std::string, std::string>& env);

// Range and consistency checks; throws a3d::Error naming the setting.
void validate(const ServerConfig& config);

// The help text: every setting with its flag, variable and default.
std::string config_help();

std::map<std::string, std::string> process_environment();

}  // namespace a3d::server
