// The config document validated once against the generated schemas (config_schema.cpp), read into the
// generated structs, then the checks a schema cannot state: unique labels and device ids, the broker's
// user and password, TLS files that must exist, absolute paths. No key, default or bound is written here.
#include "config.hpp"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>

#include "config_schema.hpp"
#include "events.hpp"
#include "generated/registry.hpp"

namespace fgc {
namespace {

[[noreturn]] void bad(const std::string& key, const std::string& value, const std::string& why) {
  throw ConfigError("config: " + key + " = " + value + ": " + why);
}

std::string absolute_path(const std::string& p) {
  return std::filesystem::absolute(std::filesystem::path(p)).lexically_normal().string();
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

// Broker client settings (as fgc_common.config.BrokerSettings): username "" = the service's own name;
// password (discouraged) wins over password_file; password_file "" = <credentials_dir>/<username>.password
// when that file exists; tls_ca non-empty = TLS.
void resolve_broker(Config& cfg) {
  auto& b = cfg.broker;
  if (b.username.empty()) b.username = kServiceName;
  b.credentials_dir = absolute_path(b.credentials_dir);
  if (!b.password.empty()) {
    cfg.broker_password_source = "broker.password";
  } else if (!b.password_file.empty()) {
    cfg.broker_password_source = absolute_path(b.password_file);
    b.password = read_secret_file("broker.password_file", cfg.broker_password_source);
  } else {
    const std::string implied = b.credentials_dir + "/" + b.username + ".password";
    std::error_code ec;
    if (std::filesystem::is_regular_file(implied, ec)) {
      b.password = read_secret_file("broker.credentials_dir", implied);
      cfg.broker_password_source = implied;
    }
  }
  const auto tls_file = [](const char* key, std::string& v) {
    if (v.empty()) return;
    const std::string p = absolute_path(v);
    std::error_code ec;
    if (!std::filesystem::is_regular_file(p, ec)) bad(std::string("broker.") + key, '"' + v + '"', "no such file");
    v = p;
  };
  tls_file("tls_ca", b.tls_ca);
  tls_file("tls_cert", b.tls_cert);
  tls_file("tls_key", b.tls_key);
  if (b.tls_cert.empty() != b.tls_key.empty())
    bad("broker.tls_cert", '"' + b.tls_cert + '"', "tls_cert and tls_key go together");
  if (!b.tls_cert.empty() && b.tls_ca.empty())
    bad("broker.tls_cert", '"' + b.tls_cert + '"', "a client certificate needs tls_ca (TLS)");
}

Config build(nlohmann::json document, const Env& env) {
  document = with_env_overrides(std::move(document), env);
  const auto problems = config_schema_problems(document, env);
  if (!problems.empty()) {
    std::string text = "config: " + std::to_string(problems.size()) + " problem(s) against schemas/config:";
    for (const auto& p : problems) text += "\n  " + p;
    throw ConfigError(text);
  }
  Config cfg;
  const auto table = [&](const char* name) {
    const auto it = document.find(name);
    return it == document.end() ? nlohmann::json::object() : *it;
  };
  try {  // the schema has checked every type: this only copies (a table left out keeps its defaults)
    table("rig").get_to(cfg.rig);
    table("broker").get_to(cfg.broker);
    table("logging").get_to(cfg.logging);
    table("camera_service").get_to(cfg.camera_service);
  } catch (const nlohmann::json::exception& e) {
    throw ConfigError(std::string("config: ") + e.what());
  }
  resolve_broker(cfg);
  auto& svc = cfg.camera_service;
  svc.spool_dir = absolute_path(svc.spool_dir);
  svc.schema_dir = absolute_path(svc.schema_dir);
  std::set<std::string> labels, devices;
  for (std::size_t i = 0; i < svc.cameras.size(); ++i) {
    const auto& c = svc.cameras[i];
    const std::string at = "camera_service.cameras[" + std::to_string(i) + "]";
    if (!labels.insert(c.label).second) bad(at + ".label", '"' + c.label + '"', "duplicate label");
    if (!devices.insert(c.device_id).second)
      bad(at + ".device_id", '"' + c.device_id + '"', "duplicate device_id (one camera cannot be opened twice)");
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
  for (const auto& o : config_model::kEnvOverrides) {
    // Read once at start, before any thread exists (getenv is unsafe only against a concurrent setenv).
    const char* v = std::getenv(o.name);  // NOLINT(concurrency-mt-unsafe)
    if (v != nullptr) env[o.name] = v;
  }
  return env;
}

Config load_config(const std::string& path, const Env& env) { return build(toml_file_to_json(path), env); }

Config load_config_text(const std::string& toml_text, const Env& env, const std::string& origin) {
  return build(toml_text_to_json(toml_text, origin), env);
}

nlohmann::json config_to_json(const Config& cfg) {
  nlohmann::json broker = cfg.broker;  // the generated writer leaves the password out
  for (const char* local : {"password_file", "credentials_dir", "tls_key"}) broker.erase(local);
  return {{"rig", cfg.rig}, {"broker", broker}, {"logging", cfg.logging}, {"camera_service", cfg.camera_service}};
}

}  // namespace fgc
