// The camera-service's typed settings, loaded from the rig TOML ([rig], [broker], [logging],
// [camera_service]) with environment overrides, validated at start with a message naming key and value.
#pragma once

#include <map>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "generated/config_model.hpp"

namespace fgc {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// one camera's settings: generated from fgc_contracts.camera_config.CameraSettings (fields and defaults)
using CameraConfig = config_model::Camera;

// The tables after the environment overrides and the one schema check, each a struct generated from its
// pydantic model (the defaults are its members'); then resolved: broker.username "" = this service's
// name, broker.password from password / password_file / credentials_dir, every path absolute.
struct Config {
  config_model::Rig rig;
  config_model::Broker broker;
  std::string broker_password_source;  // where the password came from (for the log), "" = no password
  config_model::Logging logging;
  config_model::CameraService camera_service;
};

using Env = std::map<std::string, std::string>;

// The FGC_* variables this service honours, read from the process environment.
Env environment_overrides();

// Parses, writes the environment overrides in, validates against the generated schemas (every problem,
// one a line), then runs the checks a schema cannot state; relative paths are resolved against the
// current working directory. Throws ConfigError naming the offending key (and value).
Config load_config(const std::string& path, const Env& env);
Config load_config_text(const std::string& toml_text, const Env& env, const std::string& origin = "<text>");

// The validated settings as JSON (for the config digest and the debug log).
nlohmann::json config_to_json(const Config& cfg);

// The pixel formats the service can spool, with bytes per pixel.
bool pixel_format_bytes(const std::string& name, int& bytes_per_pixel);

}  // namespace fgc
