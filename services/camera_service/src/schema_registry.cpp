#include "schema_registry.hpp"

#include <filesystem>
#include <fstream>
#include <sstream>

#define VALIJSON_USE_EXCEPTIONS 1
#include <valijson/adapters/nlohmann_json_adapter.hpp>
#include <valijson/schema.hpp>
#include <valijson/schema_parser.hpp>
#include <valijson/validation_results.hpp>
#include <valijson/validator.hpp>

namespace fgc {
namespace {

// valijson 1.0 knows draft 7 at most: drop the 2020-12 $schema URI, and the urn: $id so that local
// "#/$defs/..." references resolve inside this document instead of fetching the URN.
std::unique_ptr<valijson::Schema> compile(nlohmann::json doc, const std::string& name) {
  doc.erase("$schema");
  doc.erase("$id");
  auto schema = std::make_unique<valijson::Schema>();
  try {
    valijson::SchemaParser parser(valijson::SchemaParser::kDraft7);
    valijson::adapters::NlohmannJsonAdapter adapter(doc);
    parser.populateSchema(adapter, *schema);
  } catch (const std::exception& e) {
    throw SchemaError("schema " + name + " cannot be parsed: " + e.what());
  }
  return schema;
}

std::unique_ptr<valijson::Schema> load(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw SchemaError("cannot read schema " + path.string());
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const std::exception& e) {
    throw SchemaError("schema " + path.string() + " is not JSON: " + e.what());
  }
  return compile(std::move(doc), path.string());
}

std::string run(const valijson::Schema& schema, const nlohmann::json& value) {
  valijson::Validator validator(valijson::Validator::kStrongTypes);
  valijson::ValidationResults results;
  valijson::adapters::NlohmannJsonAdapter adapter(value);
  try {
    if (validator.validate(schema, adapter, &results)) return "";
  } catch (const std::exception& e) {
    return std::string("validator failed: ") + e.what();
  }
  std::ostringstream os;
  valijson::ValidationResults::Error err;
  int shown = 0;
  while (results.popError(err) && shown < 3) {
    if (shown++ > 0) os << "; ";
    std::string where;
    for (const auto& c : err.context) where += c;
    os << where << ": " << err.description;
  }
  std::string s = os.str();
  return s.empty() ? "invalid" : s;
}

}  // namespace

// One loaded schema file, for callers outside the registry (the config schemas).
struct LoadedSchema::Impl {
  std::unique_ptr<valijson::Schema> schema;
};
LoadedSchema::LoadedSchema(const nlohmann::json& document, const std::string& name) : impl_(std::make_unique<Impl>()) {
  impl_->schema = compile(document, name);
}
LoadedSchema::~LoadedSchema() = default;

std::vector<SchemaProblem> LoadedSchema::problems(const nlohmann::json& value) const {
  valijson::Validator validator(valijson::Validator::kStrongTypes);
  valijson::ValidationResults results;
  valijson::adapters::NlohmannJsonAdapter adapter(value);
  std::vector<SchemaProblem> out;
  try {
    if (validator.validate(*impl_->schema, adapter, &results)) return out;
  } catch (const std::exception& e) {
    out.push_back({{}, std::string("validator failed: ") + e.what()});
    return out;
  }
  valijson::ValidationResults::Error err;
  while (results.popError(err)) out.push_back({err.context, err.description});
  return out;
}

SchemaRegistry::SchemaRegistry(const std::string& dir) {
  const std::filesystem::path root(dir);
  envelope_ = load(root / "envelope.json");
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(root / "events", ec)) {
    const auto& p = entry.path();
    if (p.extension() != ".json") continue;
    data_[p.stem().string()] = load(p);
  }
  if (ec) throw SchemaError("cannot list " + (root / "events").string() + ": " + ec.message());
}

SchemaRegistry::~SchemaRegistry() = default;

std::string SchemaRegistry::validate_envelope(const nlohmann::json& envelope) const {
  return run(*envelope_, envelope);
}

std::string SchemaRegistry::validate_data(const std::string& type, const nlohmann::json& data) const {
  const auto it = data_.find(type);
  if (it == data_.end()) return "no schema for type " + type;
  return run(*it->second, data);
}

std::string SchemaRegistry::validate_message(const std::string& text) const {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    return std::string("not JSON: ") + e.what();
  }
  std::string e = validate_envelope(j);
  if (!e.empty()) return "envelope: " + e;
  e = validate_data(j.at("type").get<std::string>(), j.at("data"));
  return e.empty() ? "" : "data: " + e;
}

}  // namespace fgc
