#include "server/config.h"

#include <cctype>
#include <charconv>
#include <fstream>
#include <functional>
#include <optional>
#include <sstream>
#include <variant>

#include <nlohmann/json.hpp>

#include "core/bool_word.h"
#include "core/error.h"

extern char** environ;

namespace a3d::server {
namespace {

using Field = std::variant<std::string ServerConfig::*, int ServerConfig::*,
                           int64_t ServerConfig::*, double ServerConfig::*, bool ServerConfig::*>;

struct Setting {
  const char* name;  // JSON key; flag is --name with '_' → '-', variable A3D_NAME
  Field field;
  const char* help;
};

const Setting kSettings[] = {
    {"listen", &ServerConfig::listen, "gRPC address host:port (port 0 = any free port)"},
    {"metrics_listen", &ServerConfig::metrics_listen, "Prometheus /metrics address, empty = off"},
    {"health_listen", &ServerConfig::health_listen,
     "plaintext gRPC health-only address (probes when TLS is on), empty = off"},
    {"port_file", &ServerConfig::port_file, "write the bound gRPC port to this file"},
    {"data_dir", &ServerConfig::data_dir, "job store, results and uploaded assets"},
    {"job_store", &ServerConfig::job_store,
     "\"sqlite\" (in data_dir) or a PostgreSQL URI postgresql://host/db without password"},
    {"job_store_password_file", &ServerConfig::job_store_password_file,
     "file holding the PostgreSQL password (else PGPASSWORD / PGPASSFILE)"},
    {"job_store_connections", &ServerConfig::job_store_connections,
     "PostgreSQL connections per replica"},
    {"lease_s", &ServerConfig::lease_s,
     "shared store: lease of a running job; its replica renews it every lease_s / 3"},
    {"model_dir", &ServerConfig::model_dir, "model directory (model.json + weights)"},
    {"model_precision", &ServerConfig::model_precision, "diffusion weights/compute: f32 | bf16 | auto"},
    {"heavy_slots", &ServerConfig::heavy_slots, "concurrent heavy (diffusion) jobs"},
    {"light_workers", &ServerConfig::light_workers, "workers for render/keypoints/solve"},
    {"intra_op_threads", &ServerConfig::intra_op_threads, "threads per heavy job, 0 = auto"},
    {"render_threads", &ServerConfig::render_threads, "lavapipe threads, 0 = all cores"},
    {"render_host_small_triangles", &ServerConfig::render_host_small_triangles,
     "host-rasterise triangles over <= N pixel centres; -1 = auto, 0 = off"},
    {"solve_threads", &ServerConfig::solve_threads, "Ceres threads per solve"},
    {"max_queue", &ServerConfig::max_queue, "queued jobs before RESOURCE_EXHAUSTED"},
    {"drain_grace_s", &ServerConfig::drain_grace_s, "SIGTERM grace period for running jobs"},
    {"interrupted_policy", &ServerConfig::interrupted_policy, "after restart: report | requeue"},
    {"max_message_bytes", &ServerConfig::max_message_bytes, "gRPC send/receive message limit"},
    {"max_asset_bytes", &ServerConfig::max_asset_bytes, "largest glTF/GLB accepted"},
    {"max_texture_pixels", &ServerConfig::max_texture_pixels,
     "decoded texture pixels per asset, all images summed"},
    {"asset_cache_bytes", &ServerConfig::asset_cache_bytes, "memory for parsed assets kept between jobs"},
    {"max_prompt_chars", &ServerConfig::max_prompt_chars, "longest prompt accepted"},
    {"max_more_prompts", &ServerConfig::max_more_prompts, "most more_prompts in one Articulate job"},
    {"max_views", &ServerConfig::max_views, "most views per request"},
    {"max_image_size", &ServerConfig::max_image_size, "largest image side in pixels"},
    {"max_steps", &ServerConfig::max_steps, "most DDIM / solver / diagnostic steps"},
    {"max_timeout_s", &ServerConfig::max_timeout_s, "largest options.timeout_s accepted"},
    {"inline_result_bytes", &ServerConfig::inline_result_bytes, "results sent on the final event"},
    {"result_chunk_bytes", &ServerConfig::result_chunk_bytes, "GetResult chunk size"},
    {"max_data_bytes", &ServerConfig::max_data_bytes,
     "quota of data_dir: over it, unreferenced assets go and new work is refused; 0 = none"},
    {"asset_grace_s", &ServerConfig::asset_grace_s, "unreferenced assets younger than this are kept"},
    {"result_ttl_s", &ServerConfig::result_ttl_s, "finished jobs expire after this"},
    {"max_jobs_kept", &ServerConfig::max_jobs_kept, "finished jobs kept at most"},
    {"auth_tokens_file", &ServerConfig::auth_tokens_file, "bearer tokens, 'TOKEN SCOPES' lines"},
    {"auth_tokens", &ServerConfig::auth_tokens, "bearer tokens inline 'TOKEN=SCOPES;...'"},
    {"tls_cert_file", &ServerConfig::tls_cert_file, "server certificate chain (PEM)"},
    {"tls_key_file", &ServerConfig::tls_key_file, "server private key (PEM)"},
    {"tls_client_ca_file", &ServerConfig::tls_client_ca_file, "CA for client certs (mTLS)"},
    {"log_format", &ServerConfig::log_format, "text | json"},
    {"log_level", &ServerConfig::log_level, "trace | debug | info | warn | error"},
    {"reflection", &ServerConfig::reflection, "enable gRPC server reflection"},
    {"diagnostics", &ServerConfig::diagnostics, "enable the RunDiagnostic RPC"},
};

std::string flag_name(const char* name) {
  std::string s = name;
  for (char& c : s) if (c == '_') c = '-';
  return s;
}
std::string env_name(const char* name) {
  std::string s = "A3D_";
  for (const char* p = name; *p; ++p) s += static_cast<char>(std::toupper(*p));
  return s;
}

template <typename T>
T parse_number(const std::string& text, const std::string& where) {
  T value{};
  const char* begin = text.data();
  const char* end = begin + text.size();
  auto [ptr, ec] = std::from_chars(begin, end, value);
  if (ec != std::errc() || ptr != end || text.empty())
    invalid_argument("{}: '{}' is not a valid number", where, text);
  return value;
}

// Sets one setting from text (flags and environment).
void set_from_text(ServerConfig& config, const Setting& s, const std::string& text,
                   const std::string& where) {
  std::visit(
      [&](auto member) {
        using T = std::remove_reference_t<decltype(config.*member)>;
        if constexpr (std::is_same_v<T, std::string>) {
          config.*member = text;
        } else if constexpr (std::is_same_v<T, bool>) {
          const std::optional<bool> on = parse_bool_word(text);
          if (!on) invalid_argument("{}: '{}' is not a boolean (true/false)", where, text);
          config.*member = *on;
        } else if constexpr (std::is_same_v<T, double>) {
          char* end = nullptr;
          double v = std::strtod(text.c_str(), &end);
          if (text.empty() || *end != '\0') invalid_argument("{}: '{}' is not a number", where, text);
          config.*member = v;
        } else {
          config.*member = parse_number<T>(text, where);
        }
      },
      s.field);
}

void set_from_json(ServerConfig& config, const Setting& s, const nlohmann::json& value,
                   const std::string& where) {
  std::visit(
      [&](auto member) {
        using T = std::remove_reference_t<decltype(config.*member)>;
        if constexpr (std::is_same_v<T, std::string>) {
          if (!value.is_string()) invalid_argument("{}: expected a string", where);
          config.*member = value.get<std::string>();
        } else if constexpr (std::is_same_v<T, bool>) {
          if (!value.is_boolean()) invalid_argument("{}: expected true or false", where);
          config.*member = value.get<bool>();
        } else if constexpr (std::is_same_v<T, double>) {
          if (!value.is_number()) invalid_argument("{}: expected a number", where);
          config.*member = value.get<double>();
        } else {
          if (!value.is_number_integer()) invalid_argument("{}: expected an integer", where);
          config.*member = value.get<T>();
        }
      },
      s.field);
}

const Setting* find_setting(const std::string& name) {
  for (const Setting& s : kSettings)
    if (name == s.name) return &s;
  return nullptr;
}

void load_file(ServerConfig& config, const std::string& path) {
  std::ifstream in(path);
  if (!in) invalid_argument("config file '{}' cannot be read", path);
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    invalid_argument("config file '{}' is not valid JSON: {}", path, e.what());
  }
  if (!doc.is_object()) invalid_argument("config file '{}': expected a JSON object", path);
  for (const auto& [key, value] : doc.items()) {
    const Setting* s = find_setting(key);
    if (!s) invalid_argument("config file '{}': unknown setting '{}'", path, key);
    set_from_json(config, *s, value, fmt::format("config file '{}': '{}'", path, key));
  }
}

bool valid_host_port(const std::string& address) {
  auto colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == address.size()) return false;
  const std::string port = address.substr(colon + 1);
  for (char c : port) if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  return std::stol(port) <= 65535;
}

}  // namespace

std::map<std::string, std::string> process_environment() {
  std::map<std::string, std::string> env;
  for (char** e = environ; e && *e; ++e) {
    std::string entry = *e;
    auto eq = entry.find('=');
    if (eq != std::string::npos) env[entry.substr(0, eq)] = entry.substr(eq + 1);
  }
  return env;
}

ServerConfig load_config(const std::vector<std::string>& args,
                         const std::map<std::string, std::string>& env) {
  ServerConfig config;
  // The file comes first whatever the order on the command line, so that flags override it.
  std::string file;
  if (auto it = env.find("A3D_CONFIG"); it != env.end()) file = it->second;
  for (size_t i = 0; i < args.size(); ++i)
    if (args[i] == "--config") {
      if (i + 1 >= args.size()) invalid_argument("--config needs a file name");
      file = args[i + 1];
    }
  if (!file.empty()) load_file(config, file);

  for (const Setting& s : kSettings)
    if (auto it = env.find(env_name(s.name)); it != env.end())
      set_from_text(config, s, it->second, "environment variable " + env_name(s.name));

  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg == "--config") { ++i; continue; }
    if (arg.rfind("--", 0) != 0) invalid_argument("unexpected argument '{}'", arg);
    std::string name = arg.substr(2), value;
    bool has_value = false;
    if (auto eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_value = true;
    }
    std::string key = name;
    for (char& c : key) if (c == '-') c = '_';
    const Setting* s = find_setting(key);
    // --no-NAME turns a boolean setting off, as in the CLI and the tool (tools/args.h).
    if (!s && key.rfind("no_", 0) == 0) {
      const Setting* negated = find_setting(key.substr(3));
      if (negated && std::holds_alternative<bool ServerConfig::*>(negated->field)) {
        if (has_value) invalid_argument("flag '--{}' takes no value", name);
        set_from_text(config, *negated, "false", "flag --" + name);
        continue;
      }
    }
    if (!s) invalid_argument("unknown flag '--{}' (see --help)", name);
    if (!has_value) {
      if (std::holds_alternative<bool ServerConfig::*>(s->field)) {
        // `--name`, or `--name true|false` as two words.
        value = "true";
        if (i + 1 < args.size() && (args[i + 1] == "true" || args[i + 1] == "false")) value = args[++i];
      } else {
        if (i + 1 >= args.size()) invalid_argument("flag '--{}' needs a value", name);
        value = args[++i];
      }
    }
    set_from_text(config, *s, value, "flag --" + name);
  }
  validate(config);
  return config;
}

// A macro rather than a lambda: fmt checks format strings at compile time.
#define A3D_REQUIRE(ok, ...)             \
  do {                                   \
    if (!(ok)) invalid_argument(__VA_ARGS__); \
  } while (0)

void validate(const ServerConfig& c) {
  A3D_REQUIRE(valid_host_port(c.listen), "listen: '{}' is not host:port", c.listen);
  A3D_REQUIRE(c.metrics_listen.empty() || valid_host_port(c.metrics_listen),
          "metrics_listen: '{}' is not host:port", c.metrics_listen);
  A3D_REQUIRE(c.health_listen.empty() || valid_host_port(c.health_listen),
          "health_listen: '{}' is not host:port", c.health_listen);
  A3D_REQUIRE(!c.data_dir.empty(), "data_dir must not be empty");
  A3D_REQUIRE(c.job_store_connections >= 1 && c.job_store_connections <= 64,
          "job_store_connections: {} is outside [1, 64]", c.job_store_connections);
  A3D_REQUIRE(c.lease_s >= 1 && c.lease_s <= 3600, "lease_s: {} is outside [1, 3600]", c.lease_s);
  A3D_REQUIRE(c.job_store_password_file.empty() || !c.job_store.empty(),
          "job_store_password_file is set but job_store names no PostgreSQL database");
  A3D_REQUIRE(c.heavy_slots >= 0 && c.heavy_slots <= 64, "heavy_slots: {} is outside [0, 64]",
          c.heavy_slots);
  A3D_REQUIRE(c.light_workers >= 1 && c.light_workers <= 256, "light_workers: {} is outside [1, 256]",
          c.light_workers);
  A3D_REQUIRE(c.intra_op_threads >= 0, "intra_op_threads: {} is negative", c.intra_op_threads);
  A3D_REQUIRE(c.render_threads >= 0, "render_threads: {} is negative", c.render_threads);
  A3D_REQUIRE(c.render_host_small_triangles >= -1 && c.render_host_small_triangles <= 4096,
          "render_host_small_triangles: {} is outside [-1, 4096]", c.render_host_small_triangles);
  A3D_REQUIRE(c.solve_threads >= 1, "solve_threads: {} must be at least 1", c.solve_threads);
  A3D_REQUIRE(c.max_queue >= 1 && c.max_queue <= 100000, "max_queue: {} is outside [1, 100000]",
          c.max_queue);
  A3D_REQUIRE(c.drain_grace_s >= 0, "drain_grace_s: {} is negative", c.drain_grace_s);
  A3D_REQUIRE(c.interrupted_policy == "report" || c.interrupted_policy == "requeue",
          "interrupted_policy: '{}' is not 'report' or 'requeue'", c.interrupted_policy);
  A3D_REQUIRE(c.max_message_bytes >= (1 << 20) && c.max_message_bytes <= (2047LL << 20),
          "max_message_bytes: {} is outside [1 MiB, 2047 MiB]", c.max_message_bytes);
  A3D_REQUIRE(c.max_asset_bytes >= 1024, "max_asset_bytes: {} is below 1 KiB", c.max_asset_bytes);
  A3D_REQUIRE(c.max_asset_bytes <= c.max_message_bytes - 4096,
          "max_asset_bytes ({}) must leave room inside max_message_bytes ({}) for the request",
          c.max_asset_bytes, c.max_message_bytes);
  A3D_REQUIRE(c.max_texture_pixels >= (1 << 20), "max_texture_pixels: {} is below 1048576 (1024²)",
          c.max_texture_pixels);
  A3D_REQUIRE(c.asset_cache_bytes >= 0, "asset_cache_bytes: {} is negative", c.asset_cache_bytes);
  A3D_REQUIRE(c.max_prompt_chars >= 1, "max_prompt_chars: {} must be at least 1", c.max_prompt_chars);
  A3D_REQUIRE(c.max_more_prompts >= 0 && c.max_more_prompts <= 10000,
          "max_more_prompts: {} is outside [0, 10000]", c.max_more_prompts);
  A3D_REQUIRE(c.max_views >= 1 && c.max_views <= 64, "max_views: {} is outside [1, 64]", c.max_views);
  A3D_REQUIRE(c.max_image_size >= 16 && c.max_image_size <= 8192,
          "max_image_size: {} is outside [16, 8192]", c.max_image_size);
  A3D_REQUIRE(c.max_steps >= 1, "max_steps: {} must be at least 1", c.max_steps);
  // A bound keeps steady_clock + timeout within range (1e300 s would overflow the conversion).
  A3D_REQUIRE(c.max_timeout_s >= 1 && c.max_timeout_s <= 365 * 24 * 3600.0,
          "max_timeout_s: {} is outside [1, 31536000]", c.max_timeout_s);
  A3D_REQUIRE(c.inline_result_bytes >= 0 && c.inline_result_bytes <= c.max_message_bytes / 2,
          "inline_result_bytes: {} must be within [0, max_message_bytes / 2]",
          c.inline_result_bytes);
  A3D_REQUIRE(c.result_chunk_bytes >= 1024 && c.result_chunk_bytes <= c.max_message_bytes / 2,
          "result_chunk_bytes: {} must be within [1 KiB, max_message_bytes / 2]",
          c.result_chunk_bytes);
  A3D_REQUIRE(c.max_data_bytes == 0 || c.max_data_bytes >= c.max_asset_bytes,
          "max_data_bytes: {} must be 0 (none) or hold at least one asset (max_asset_bytes {})",
          c.max_data_bytes, c.max_asset_bytes);
  A3D_REQUIRE(c.max_data_bytes >= 0, "max_data_bytes: {} is negative", c.max_data_bytes);
  A3D_REQUIRE(c.asset_grace_s >= 0, "asset_grace_s: {} is negative", c.asset_grace_s);
  A3D_REQUIRE(c.result_ttl_s > 0, "result_ttl_s: {} must be positive", c.result_ttl_s);
  A3D_REQUIRE(c.max_jobs_kept >= 1, "max_jobs_kept: {} must be at least 1", c.max_jobs_kept);
  A3D_REQUIRE(c.tls_cert_file.empty() == c.tls_key_file.empty(),
          "tls_cert_file and tls_key_file must be set together");
  A3D_REQUIRE(c.tls_client_ca_file.empty() || !c.tls_cert_file.empty(),
          "tls_client_ca_file (mutual TLS) needs tls_cert_file and tls_key_file");
  A3D_REQUIRE(c.model_precision == "f32" || c.model_precision == "bf16" || c.model_precision == "auto",
          "model_precision: '{}' is not f32, bf16 or auto", c.model_precision);
  A3D_REQUIRE(c.log_format == "text" || c.log_format == "json", "log_format: '{}' is not text or json",
          c.log_format);
  static const char* kLevels[] = {"trace", "debug", "info", "warn", "error", "critical", "off"};
  bool level_ok = false;
  for (const char* l : kLevels) level_ok |= c.log_level == l;
  A3D_REQUIRE(level_ok, "log_level: '{}' is not one of trace, debug, info, warn, error", c.log_level);
  for (const std::string* file : {&c.tls_cert_file, &c.tls_key_file, &c.tls_client_ca_file,
                                  &c.auth_tokens_file, &c.job_store_password_file}) {
    if (file->empty()) continue;
    std::ifstream in(*file);
    A3D_REQUIRE(static_cast<bool>(in), "file '{}' cannot be read", *file);
  }
}

std::string config_help() {
  std::ostringstream out;
  out << "usage: articulate3d-server [--config FILE.json] [--setting VALUE ...]\n\n"
         "Settings (JSON key / --flag / A3D_VARIABLE; flags override the environment, which\n"
         "overrides the file). A boolean is --name, --name=true|false or --no-name:\n";
  ServerConfig defaults;
  for (const Setting& s : kSettings) {
    std::string def = std::visit(
        [&](auto member) -> std::string {
          using T = std::remove_reference_t<decltype(defaults.*member)>;
          if constexpr (std::is_same_v<T, std::string>) return "\"" + defaults.*member + "\"";
          else if constexpr (std::is_same_v<T, bool>) return defaults.*member ? "true" : "false";
          else return fmt::format("{}", defaults.*member);
        },
        s.field);
    out << fmt::format("  --{:<22} {:<24} {} (default {})\n", flag_name(s.name), env_name(s.name),
                       s.help, def);
  }
  return out.str();
}

}  // namespace a3d::server
