// Purpose: the camera-service's typed settings, loaded from the rig TOML ([rig], [broker], [logging],
// [camera_service]) with environment overrides, validated at start with a message naming key and value.
#pragma once

#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "generated/registry.hpp"

namespace fgc {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CameraConfig {
  std::string label;
  std::string device_id;  // serial number, user id, device id or IPv4 address
  std::string pixel_format = "Mono8";
  std::int64_t width = 0;
  std::int64_t height = 0;
  std::int64_t offset_x = 0;
  std::int64_t offset_y = 0;
  double exposure_us = 10000.0;
  double gain_db = 0.0;
  std::int64_t packet_size = 1400;      // GevSCPSPacketSize, bytes; never auto-negotiated
  std::int64_t inter_packet_delay = 0;  // GevSCPD, device ticks
  std::int64_t frame_timeout_ms = 3000;
};

struct Config {
  std::string rig_name = "rig1";
  std::string broker_host = "127.0.0.1";
  int broker_port = 1883;
  int keepalive_s = 30;
  // [broker] credentials and TLS: the same keys as fgc_common.config.BrokerSettings.
  std::string broker_username = "camera_service";  // "" in the file = the service's own name
  std::string broker_password;                     // resolved from password / password_file / credentials_dir
  std::string broker_password_source;              // where it came from (for the log), "" = no password
  std::string broker_credentials_dir;              // absolute, normalised
  std::string broker_tls_ca;                       // non-empty = connect with TLS, verifying the broker with it
  std::string broker_tls_cert;                     // optional client certificate (with tls_key)
  std::string broker_tls_key;
  std::string log_level = "INFO";
  std::string log_format = "text";
  std::string spool_dir;                                 // absolute, normalised
  std::string schema_dir;                                // absolute, normalised
  std::int64_t spool_max_bytes = std::int64_t{1} << 30;  // 1 GiB; a frame beyond it is refused (spool.full)
  // a trigger whose envelope time is further from now (either way) is refused: the registry's expiry
  std::int64_t trigger_max_age_ms = std::int64_t{registry::event::kCameraTrigger.expiry_s} * 1000;
  // Memory per camera (docs/performance.md, target 5): stream_buffers x the frame's payload, plus Aravis'
  // AF_PACKET receive ring (~32 MiB) when packet_socket is on and the process has CAP_NET_RAW.
  int stream_buffers = 4;
  bool packet_socket = true;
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
