// Purpose: JSON-Schema validation (valijson) of envelopes and event data, with the schema files of
// schemas/ loaded at run time; schemas are parsed with draft-7 semantics (they use only draft-7 keywords + $defs).
#pragma once

#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace valijson {
class Schema;
}

namespace fgc {

class SchemaError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One validation problem: where (valijson's context, "<root>", "[key]", "[0]", ...) and what.
struct SchemaProblem {
  std::vector<std::string> context;
  std::string description;
};

// One schema document (same rules as the registry's files), validating any JSON value.
class LoadedSchema {
 public:
  LoadedSchema(const nlohmann::json& document, const std::string& name);  // throws SchemaError
  ~LoadedSchema();
  LoadedSchema(const LoadedSchema&) = delete;
  LoadedSchema& operator=(const LoadedSchema&) = delete;
  std::vector<SchemaProblem> problems(const nlohmann::json& value) const;  // every one valijson reports

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class SchemaRegistry {
 public:
  // Loads <dir>/envelope.json and every <dir>/events/<type>.json. Throws SchemaError.
  explicit SchemaRegistry(const std::string& dir);
  ~SchemaRegistry();
  SchemaRegistry(const SchemaRegistry&) = delete;
  SchemaRegistry& operator=(const SchemaRegistry&) = delete;

  bool has_type(const std::string& type) const { return data_.count(type) != 0; }
  // Return "" when valid, else a short description of the first errors.
  std::string validate_envelope(const nlohmann::json& envelope) const;
  std::string validate_data(const std::string& type, const nlohmann::json& data) const;
  // Envelope and data of a whole serialized message.
  std::string validate_message(const std::string& text) const;

 private:
  std::unique_ptr<valijson::Schema> envelope_;
  std::map<std::string, std::unique_ptr<valijson::Schema>> data_;
};

}  // namespace fgc
