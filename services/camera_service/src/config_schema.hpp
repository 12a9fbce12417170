// Purpose: the one config contract: the C++ view of the rig TOML (converted to JSON) is validated
// against the JSON Schemas generated from the Python models (schemas/config/<table>.json, unknown keys
// forbidden) before the camera-service's own checks; every problem is reported, naming table and key.
#pragma once

#include <iterator>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "config.hpp"
#include "generated/registry.hpp"

namespace fgc {

// The tables this service reads (the registry's roster), each with its schema file schemas/config/<table>.json.
inline const std::vector<std::string>& config_tables() {
  static const std::vector<std::string> kTables(std::begin(registry::kConfigTables), std::end(registry::kConfigTables));
  return kTables;
}

// A TOML document as JSON (integers stay integers, dates become their TOML text).
nlohmann::json toml_file_to_json(const std::string& path);  // throws ConfigError (unreadable, bad TOML)
nlohmann::json toml_text_to_json(const std::string& text);

// The document with each FGC_<TABLE>__<KEY> variable of env written into it as its key's JSON type (text
// that is not of that type stays a string, for the schema to refuse by name).
nlohmann::json with_env_overrides(nlohmann::json document, const Env& env);

// Every schema problem of the tables present, as "[table] key.path: what"; empty when valid.
// schema_dir holds config/<table>.json. Throws ConfigError when a schema file cannot be loaded.
std::vector<std::string> config_schema_problems(const nlohmann::json& document, const std::string& schema_dir);

// The schema_dir the document names ([camera_service] schema_dir, FGC_CAMERA_SERVICE__SCHEMA_DIR,
// else "schemas"), absolute.
std::string config_schema_dir(const nlohmann::json& document, const Env& env);

// The start path and --check-config: schema check first (all problems), then load_config's own checks.
// Throws ConfigError whose text lists every problem, one a line.
Config load_validated_config(const std::string& path, const Env& env);

}  // namespace fgc
