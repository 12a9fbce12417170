// The config document: the rig TOML as JSON, the FGC_<TABLE>__<KEY> overrides written into it, and its one
// validation against the schemas generated from the Python models (embedded in generated/config_model.hpp,
// unknown keys forbidden), every problem named by table, key and value.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "config.hpp"

namespace fgc {

// A TOML document as JSON (integers stay integers; dates, and floats that JSON cannot hold such as nan,
// become their TOML text, for the schema to refuse by name).
nlohmann::json toml_file_to_json(const std::string& path);  // throws ConfigError (unreadable, bad TOML)
nlohmann::json toml_text_to_json(const std::string& text, const std::string& origin = "<text>");

// The document with each FGC_<TABLE>__<KEY> variable of env written into it as its key's JSON type (text
// that is not of that type stays a string, for the schema to refuse by name). Throws ConfigError for a
// variable that is no override.
nlohmann::json with_env_overrides(nlohmann::json document, const Env& env);

// Every schema problem of the roster's tables, as "[table] key.path = value: what it must be", a value an
// override of env wrote naming that variable; empty when valid. A table left out takes its defaults.
std::vector<std::string> config_schema_problems(const nlohmann::json& document, const Env& env = {});

}  // namespace fgc
