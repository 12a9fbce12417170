// The checks the config schema cannot state (and the values a schema-less load_config_text still needs):
// keys, defaults and bounds come from the generated config_model.hpp, never written here.
#include "config.hpp"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <type_traits>

#include <toml.hpp>

#include "events.hpp"
#include "generated/registry.hpp"
#include "labels.hpp"

extern char** environ;

namespace fgc {
namespace {

std::string pixel_format_names() {
  std::string out;
  for (const auto& f : registry::kPixelFormats) out += (out.empty() ? "" : ", ") + std::string(f.name);
  return out;
}

namespace model = config_model;
using model::kEnvKeys;
const std::set<std::string>& kServiceKeys = model::camera_service::kKeys;
const std::set<std::string>& kCameraKeys = model::camera::kKeys;

std::string show(const toml::value& v) {
  std::ostringstream os;
  if (v.is_string())
    os << '"' << v.as_string().str << '"';
  else if (v.is_integer())
    os << v.as_integer();
  else if (v.is_floating())
    os << v.as_floating();
  else if (v.is_boolean())
    os << (v.as_boolean() ? "true" : "false");
  else if (v.is_array())
    os << "<array>";
  else if (v.is_table())
    os << "<table>";
  else
    os << "<value>";
  return os.str();
}

[[noreturn]] void bad(const std::string& key, const std::string& value, const std::string& why) {
  throw ConfigError("config: " + key + " = " + value + ": " + why);
}

const toml::table* table_or_null(const toml::value& root, const std::string& name) {
  const auto& t = root.as_table();
  const auto it = t.find(name);
  if (it == t.end()) return nullptr;
  if (!it->second.is_table()) bad("[" + name + "]", show(it->second), "must be a table");
  return &it->second.as_table();
}

const toml::value* get(const toml::table* t, const std::string& key) {
  if (t == nullptr) return nullptr;
  const auto it = t->find(key);
  return it == t->end() ? nullptr : &it->second;
}

std::string as_string(const toml::value& v, const std::string& key, std::size_t max_len = 4096) {
  if (!v.is_string()) bad(key, show(v), "must be a string");
  std::string s = v.as_string().str;
  if (s.empty()) bad(key, show(v), "must not be empty");
  if (s.size() > max_len) bad(key, show(v), "longer than " + std::to_string(max_len) + " characters");
  return s;
}

std::int64_t as_int(const toml::value& v, const std::string& key, std::int64_t lo, std::int64_t hi) {
  if (!v.is_integer()) bad(key, show(v), "must be an integer");
  const std::int64_t x = v.as_integer();
  if (x < lo || x > hi) bad(key, show(v), "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return x;
}

double as_number(const toml::value& v, const std::string& key, double lo, double hi) {
  double x = 0;
  if (v.is_floating())
    x = v.as_floating();
  else if (v.is_integer())
    x = static_cast<double>(v.as_integer());
  else
    bad(key, show(v), "must be a number");
  if (!std::isfinite(x) || x < lo || x > hi) {
    std::ostringstream os;
    os << "must be a finite number in [" << lo << ", " << hi << "]";
    bad(key, show(v), os.str());
  }
  return x;
}

std::int64_t as_int(const toml::value& v, const std::string& key, model::Range<std::int64_t> r) {
  return as_int(v, key, r.lo, r.hi);
}

double as_number(const toml::value& v, const std::string& key, model::Range<double> r) {
  return as_number(v, key, r.lo, r.hi);
}

std::int64_t env_int(const Env& env, const std::string& name, std::int64_t lo, std::int64_t hi) {
  const std::string& text = env.at(name);
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || errno != 0 || x < lo || x > hi)
    bad(name, '"' + text + '"', "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return x;
}

std::int64_t env_int(const Env& env, const std::string& name, model::Range<std::int64_t> r) {
  return env_int(env, name, r.lo, r.hi);
}

// pydantic's lax booleans for an environment string, as the Python services read FGC_* variables.
bool env_bool(const Env& env, const std::string& name) {
  std::string text = env.at(name);
  for (auto& ch : text) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (text == "1" || text == "true" || text == "t" || text == "yes" || text == "y" || text == "on") return true;
  if (text == "0" || text == "false" || text == "f" || text == "no" || text == "n" || text == "off") return false;
  bad(name, '"' + env.at(name) + '"', "must be true or false");
}

std::string absolute_path(const std::string& p) {
  return std::filesystem::absolute(std::filesystem::path(p)).lexically_normal().string();
}

// A [broker] string that may be empty ("" = the default behaviour), the environment winning.
std::string broker_string(const toml::table* broker, const Env& env, const std::string& key, std::string value) {
  if (const auto* x = get(broker, key)) {
    if (!x->is_string()) bad("broker." + key, show(*x), "must be a string");
    value = x->as_string().str;
  }
  std::string env_key = "FGC_BROKER__" + key;
  for (auto& ch : env_key) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  if (env.count(env_key)) value = env.at(env_key);
  return value;
}

std::string read_secret_file(const std::string& key, const std::string& path) {
  std::ifstream in(path);
  if (!in) bad(key, '"' + path + '"', "cannot read the password file");
  std::string line;
  std::getline(in, line);
  while (!line.empty() && (line.back() == '\r' || line.back() == '\n' || line.back() == ' ')) line.pop_back();
  if (line.empty()) bad(key, '"' + path + '"', "the password file is empty");
  return line;
}

// Broker client settings (as fgc_common.config.BrokerSettings): username ""
// = the service's own name; password (discouraged) wins over password_file; password_file "" =
// <credentials_dir>/<username>.password when that file exists; tls_ca non-empty = TLS.
void read_credentials(const toml::table* broker, const Env& env, Config& cfg) {
  cfg.broker_username = broker_string(broker, env, "username", "");
  if (cfg.broker_username.empty()) cfg.broker_username = kServiceName;
  cfg.broker_credentials_dir =
      absolute_path(broker_string(broker, env, "credentials_dir", model::broker::kCredentialsDirDefault));
  const std::string password = broker_string(broker, env, "password", "");
  const std::string password_file = broker_string(broker, env, "password_file", "");
  if (!password.empty()) {
    cfg.broker_password = password;
    cfg.broker_password_source = "broker.password";
  } else if (!password_file.empty()) {
    cfg.broker_password = read_secret_file("broker.password_file", absolute_path(password_file));
    cfg.broker_password_source = absolute_path(password_file);
  } else {
    const std::string implied = cfg.broker_credentials_dir + "/" + cfg.broker_username + ".password";
    std::error_code ec;
    if (std::filesystem::is_regular_file(implied, ec)) {
      cfg.broker_password = read_secret_file("broker.credentials_dir", implied);
      cfg.broker_password_source = implied;
    }
  }
  const auto tls_file = [&](const char* key) -> std::string {
    std::string v = broker_string(broker, env, key, "");
    if (v.empty()) return v;
    std::string p = absolute_path(v);
    std::error_code ec;
    if (!std::filesystem::is_regular_file(p, ec)) bad(std::string("broker.") + key, '"' + v + '"', "no such file");
    return p;
  };
  cfg.broker_tls_ca = tls_file("tls_ca");
  cfg.broker_tls_cert = tls_file("tls_cert");
  cfg.broker_tls_key = tls_file("tls_key");
  if (cfg.broker_tls_cert.empty() != cfg.broker_tls_key.empty())
    bad("broker.tls_cert", '"' + cfg.broker_tls_cert + '"', "tls_cert and tls_key go together");
  if (!cfg.broker_tls_cert.empty() && cfg.broker_tls_ca.empty())
    bad("broker.tls_cert", '"' + cfg.broker_tls_cert + '"', "a client certificate needs tls_ca (TLS)");
}

CameraConfig parse_camera(const toml::value& v, std::size_t index) {
  const std::string prefix = "camera_service.cameras[" + std::to_string(index) + "]";
  if (!v.is_table()) bad(prefix, show(v), "must be a table ([[camera_service.cameras]])");
  const auto& t = v.as_table();
  for (const auto& kv : t)
    if (kCameraKeys.count(kv.first) == 0) bad(prefix + "." + kv.first, show(kv.second), "unknown key");

  CameraConfig c;
  // every key of the generated model, with its bounds: a new camera setting needs no line here
  const auto read = [&](const char* k, auto& member, bool required, auto bounds) {
    const toml::value* x = get(&t, k);
    if (x == nullptr) {
      if (required) throw ConfigError("config: " + prefix + "." + k + " is required");
      return;
    }
    using T = std::decay_t<decltype(member)>;
    if constexpr (std::is_same_v<T, std::string>)
      member = as_string(*x, prefix + "." + k, bounds);
    else if constexpr (std::is_same_v<T, double>)
      member = as_number(*x, prefix + "." + k, bounds);
    else
      member = as_int(*x, prefix + "." + k, bounds);
  };
  model::visit_camera(c, read);
  std::string why;
  if (!is_valid_label(c.label, &why)) bad(prefix + ".label", '"' + c.label + '"', why);
  int bpp = 0;
  if (!pixel_format_bytes(c.pixel_format, bpp))
    bad(prefix + ".pixel_format", '"' + c.pixel_format + '"', "must be one of " + pixel_format_names());
  return c;
}

Config build(const toml::value& root, const Env& env) {
  if (!root.is_table()) throw ConfigError("config: the document is not a table");
  for (const auto& kv : env)
    if (kEnvKeys.count(kv.first) == 0) throw ConfigError("config: unknown environment override " + kv.first);
  Config cfg;

  const toml::table* rig = table_or_null(root, "rig");
  if (const auto* x = get(rig, "name")) cfg.rig_name = as_string(*x, "rig.name", 64);
  if (env.count("FGC_RIG__NAME")) cfg.rig_name = env.at("FGC_RIG__NAME");
  // The rig name is a topic segment: same character rules as a label ("cmd" is fine here).
  if (!is_valid_label(cfg.rig_name) && cfg.rig_name != "cmd")
    bad("rig.name", '"' + cfg.rig_name + '"', "must match [A-Za-z0-9_-]{1,32}");

  const toml::table* broker = table_or_null(root, "broker");
  if (const auto* x = get(broker, "host")) cfg.broker_host = as_string(*x, "broker.host", 255);
  if (const auto* x = get(broker, "port"))
    cfg.broker_port = static_cast<int>(as_int(*x, "broker.port", model::broker::kPort));
  if (const auto* x = get(broker, "keepalive_s"))
    cfg.keepalive_s = static_cast<int>(as_int(*x, "broker.keepalive_s", model::broker::kKeepaliveS));
  if (env.count("FGC_BROKER__HOST")) {
    cfg.broker_host = env.at("FGC_BROKER__HOST");
    if (cfg.broker_host.empty()) bad("FGC_BROKER__HOST", "\"\"", "must not be empty");
  }
  if (env.count("FGC_BROKER__PORT"))
    cfg.broker_port = static_cast<int>(env_int(env, "FGC_BROKER__PORT", model::broker::kPort));
  if (env.count("FGC_BROKER__KEEPALIVE_S"))
    cfg.keepalive_s = static_cast<int>(env_int(env, "FGC_BROKER__KEEPALIVE_S", model::broker::kKeepaliveS));
  read_credentials(broker, env, cfg);

  const toml::table* logging = table_or_null(root, "logging");
  if (const auto* x = get(logging, "level")) cfg.log_level = as_string(*x, "logging.level", 16);
  if (const auto* x = get(logging, "format")) cfg.log_format = as_string(*x, "logging.format", 16);
  if (env.count("FGC_LOGGING__LEVEL")) cfg.log_level = env.at("FGC_LOGGING__LEVEL");
  if (env.count("FGC_LOGGING__FORMAT")) cfg.log_format = env.at("FGC_LOGGING__FORMAT");
  for (auto& ch : cfg.log_level) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  if (cfg.log_level != "DEBUG" && cfg.log_level != "INFO" && cfg.log_level != "WARNING" && cfg.log_level != "ERROR")
    bad("logging.level", '"' + cfg.log_level + '"', "must be DEBUG, INFO, WARNING or ERROR");
  if (cfg.log_format != "text" && cfg.log_format != "json")
    bad("logging.format", '"' + cfg.log_format + '"', "must be \"text\" or \"json\"");

  const toml::table* svc = table_or_null(root, "camera_service");
  if (svc == nullptr) throw ConfigError("config: [camera_service] table is required");
  for (const auto& kv : *svc)
    if (kServiceKeys.count(kv.first) == 0) bad("camera_service." + kv.first, show(kv.second), "unknown key");
  std::string spool = model::camera_service::kSpoolDirDefault;
  std::string schemas = model::camera_service::kSchemaDirDefault;
  if (const auto* x = get(svc, "spool_dir")) spool = as_string(*x, "camera_service.spool_dir");
  if (const auto* x = get(svc, "schema_dir")) schemas = as_string(*x, "camera_service.schema_dir");
  if (env.count("FGC_CAMERA_SERVICE__SPOOL_DIR")) spool = env.at("FGC_CAMERA_SERVICE__SPOOL_DIR");
  if (env.count("FGC_CAMERA_SERVICE__SCHEMA_DIR")) schemas = env.at("FGC_CAMERA_SERVICE__SCHEMA_DIR");
  if (spool.empty()) bad("camera_service.spool_dir", "\"\"", "must not be empty");
  if (schemas.empty()) bad("camera_service.schema_dir", "\"\"", "must not be empty");
  cfg.spool_dir = absolute_path(spool);
  cfg.schema_dir = absolute_path(schemas);
  if (const auto* x = get(svc, "spool_max_bytes"))
    cfg.spool_max_bytes = as_int(*x, "camera_service.spool_max_bytes", model::camera_service::kSpoolMaxBytes);
  if (env.count("FGC_CAMERA_SERVICE__SPOOL_MAX_BYTES"))
    cfg.spool_max_bytes = env_int(env, "FGC_CAMERA_SERVICE__SPOOL_MAX_BYTES", model::camera_service::kSpoolMaxBytes);
  if (const auto* x = get(svc, "trigger_max_age_ms"))
    cfg.trigger_max_age_ms = as_int(*x, "camera_service.trigger_max_age_ms", model::camera_service::kTriggerMaxAgeMs);
  if (env.count("FGC_CAMERA_SERVICE__TRIGGER_MAX_AGE_MS"))
    cfg.trigger_max_age_ms =
        env_int(env, "FGC_CAMERA_SERVICE__TRIGGER_MAX_AGE_MS", model::camera_service::kTriggerMaxAgeMs);

  if (const auto* x = get(svc, "stream_buffers"))
    cfg.stream_buffers =
        static_cast<int>(as_int(*x, "camera_service.stream_buffers", model::camera_service::kStreamBuffers));
  if (env.count("FGC_CAMERA_SERVICE__STREAM_BUFFERS"))
    cfg.stream_buffers =
        static_cast<int>(env_int(env, "FGC_CAMERA_SERVICE__STREAM_BUFFERS", model::camera_service::kStreamBuffers));
  if (const auto* x = get(svc, "packet_socket")) {
    if (!x->is_boolean()) bad("camera_service.packet_socket", show(*x), "must be true or false");
    cfg.packet_socket = x->as_boolean();
  }
  if (env.count("FGC_CAMERA_SERVICE__PACKET_SOCKET"))
    cfg.packet_socket = env_bool(env, "FGC_CAMERA_SERVICE__PACKET_SOCKET");

  const toml::value* cams = get(svc, "cameras");
  if (cams == nullptr)
    throw ConfigError("config: camera_service.cameras: at least one [[camera_service.cameras]] is required");
  if (!cams->is_array()) bad("camera_service.cameras", show(*cams), "must be an array of tables");
  const auto& arr = cams->as_array();
  if (arr.size() < model::kCameras.lo || arr.size() > model::kCameras.hi)
    bad("camera_service.cameras", std::to_string(arr.size()) + " entries",
        "must hold " + std::to_string(model::kCameras.lo) + " to " + std::to_string(model::kCameras.hi) + " cameras");
  std::set<std::string> labels, devices;
  for (std::size_t i = 0; i < arr.size(); ++i) {
    CameraConfig c = parse_camera(arr[i], i);
    if (!labels.insert(c.label).second)
      bad("camera_service.cameras[" + std::to_string(i) + "].label", '"' + c.label + '"', "duplicate label");
    if (!devices.insert(c.device_id).second)
      bad("camera_service.cameras[" + std::to_string(i) + "].device_id", '"' + c.device_id + '"',
          "duplicate device_id (one camera cannot be opened twice)");
    cfg.cameras.push_back(std::move(c));
  }
  return cfg;
}

}  // namespace

bool pixel_format_bytes(const std::string& name, int& bytes_per_pixel) {
  for (const auto& f : registry::kPixelFormats) {
    if (name == f.name) {
      bytes_per_pixel = f.bytes_per_pixel;
      return true;
    }
  }
  return false;
}

Env environment_overrides() {
  Env env;
  for (const std::string& key : kEnvKeys) {
    // Read once at start, before any thread exists (getenv is unsafe only against a concurrent setenv).
    const char* v = std::getenv(key.c_str());  // NOLINT(concurrency-mt-unsafe)
    if (v != nullptr) env[key] = v;
  }
  return env;
}

Config load_config(const std::string& path, const Env& env) {
  toml::value root;
  try {
    root = toml::parse(path);
  } catch (const toml::syntax_error& e) {
    throw ConfigError(std::string("config: TOML syntax error: ") + e.what());
  } catch (const std::exception& e) {
    throw ConfigError("config: cannot read " + path + ": " + e.what());
  }
  try {
    return build(root, env);
  } catch (const toml::exception& e) {
    throw ConfigError(std::string("config: ") + e.what());
  }
}

Config load_config_text(const std::string& toml_text, const Env& env, const std::string& origin) {
  std::istringstream in(toml_text);
  toml::value root;
  try {
    root = toml::parse(in, origin);
  } catch (const toml::syntax_error& e) {
    throw ConfigError(std::string("config: TOML syntax error: ") + e.what());
  }
  return build(root, env);
}

nlohmann::json config_to_json(const Config& cfg) {
  nlohmann::json cams = nlohmann::json::array();
  for (const auto& c : cfg.cameras) cams.push_back(model::camera_to_json(c));
  return {{"rig", {{"name", cfg.rig_name}}},
          {"broker",
           {{"host", cfg.broker_host},
            {"port", cfg.broker_port},
            {"keepalive_s", cfg.keepalive_s},
            {"username", cfg.broker_username},  // never the password
            {"tls_ca", cfg.broker_tls_ca},
            {"tls_cert", cfg.broker_tls_cert}}},
          {"logging", {{"level", cfg.log_level}, {"format", cfg.log_format}}},
          {"camera_service",
           {{"spool_dir", cfg.spool_dir},
            {"schema_dir", cfg.schema_dir},
            {"spool_max_bytes", cfg.spool_max_bytes},
            {"trigger_max_age_ms", cfg.trigger_max_age_ms},
            {"stream_buffers", cfg.stream_buffers},
            {"packet_socket", cfg.packet_socket},
            {"cameras", cams}}}};
}

}  // namespace fgc
