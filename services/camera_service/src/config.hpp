// Purpose: the camera-service's typed settings, loaded from the rig TOML ([rig], [broker], [logging],
// [camera_service]) with environment overrides, validated at start with a message naming key and value.
#pragma once

#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "generated/config_model.hpp"
#include "generated/registry.hpp"

namespace fgc {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// one camera's settings: generated from fgc_contracts.camera_config.CameraSettings (fields and defaults)
using CameraConfig = config_model::Camera;

// The tables after the environment overrides, with the defaults of the generated model; the broker's
// password and paths resolved.
struct Config {
  std::string rig_name = config_model::rig::kNameDefault;
  std::string broker_host = config_model::broker::kHostDefault;
  int broker_port = static_cast<int>(config_model::broker::kPortDefault);
  int keepalive_s = static_cast<int>(config_model::broker::kKeepaliveSDefault);
  // [broker] credentials and TLS: the same keys as fgc_common.config.BrokerSettings.
  std::string broker_username = "camera_service";  // "" in the file = the service's own name
  std::string broker_password;                     // resolved from password / password_file / credentials_dir
  std::string broker_password_source;              // where it came from (for the log), "" = no password
  std::string broker_credentials_dir;              // absolute, normalised
  std::string broker_tls_ca;                       // non-empty = connect with TLS, verifying the broker with it
  std::string broker_tls_cert;                     // optional client certificate (with tls_key)
  std::string broker_tls_key;
  std::string log_level = config_model::logging::kLevelDefault;
  std::string log_format = config_model::logging::kFormatDefault;
  std::string spool_dir;                                                               // absolute, normalised
  std::string schema_dir;                                                              // absolute, normalised
  std::int64_t spool_max_bytes = config_model::camera_service::kSpoolMaxBytesDefault;  // past it: spool.full
  // a trigger whose envelope time is further from now (either way) is refused: the registry's expiry
  std::int64_t trigger_max_age_ms = config_model::camera_service::kTriggerMaxAgeMsDefault;
  // Memory per camera (docs/performance.md, target 5): stream_buffers x the frame's payload, plus Aravis'
  // AF_PACKET receive ring (~32 MiB) when packet_socket is on and the process has CAP_NET_RAW.
  int stream_buffers = static_cast<int>(config_model::camera_service::kStreamBuffersDefault);
  bool packet_socket = config_model::camera_service::kPacketSocketDefault;
  std::vector<CameraConfig> cameras;
};

using Env = std::map<std::string, std::string>;

// The FGC_* variables this service honours, read from the process environment.
Env environment_overrides();

// Parses and validates; relative paths are resolved against the current working directory.
// Throws ConfigError naming the offending key (and value).
Config load_config(const std::string& path, const Env& env);
Config load_config_text(const std::string& toml_text, const Env& env, const std::string& origin = "<text>");

// The validated settings as JSON (for the config digest and the debug log).
nlohmann::json config_to_json(const Config& cfg);

// The pixel formats the service can spool, with bytes per pixel.
bool pixel_format_bytes(const std::string& name, int& bytes_per_pixel);

}  // namespace fgc
