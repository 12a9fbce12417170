#include "config_schema.hpp"

#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <sstream>

#include <toml.hpp>

#include "generated/config_model.hpp"
#include "schema_registry.hpp"

namespace fgc {
namespace {

nlohmann::json to_json(const toml::value& v) {
  if (v.is_table()) {
    nlohmann::json j = nlohmann::json::object();
    for (const auto& [k, x] : v.as_table()) j[k] = to_json(x);
    return j;
  }
  if (v.is_array()) {
    nlohmann::json j = nlohmann::json::array();
    for (const auto& x : v.as_array()) j.push_back(to_json(x));
    return j;
  }
  if (v.is_string()) return v.as_string().str;
  if (v.is_integer()) return v.as_integer();
  if (v.is_floating()) return v.as_floating();
  if (v.is_boolean()) return v.as_boolean();
  std::ostringstream os;  // dates and times: their TOML text (no schema of ours takes one)
  os << v;
  return os.str();
}

// valijson's context ["<root>", "[cameras]", "[0]", "[width]"] -> "cameras[0].width"
std::string key_path(const std::vector<std::string>& context) {
  std::string out;
  for (const auto& c : context) {
    if (c == "<root>" || c.size() < 2) continue;
    const std::string inner = c.substr(1, c.size() - 2);
    const bool index = !inner.empty() && inner.find_first_not_of("0123456789") == std::string::npos;
    if (index)
      out += "[" + inner + "]";
    else
      out += (out.empty() ? "" : ".") + inner;
  }
  return out.empty() ? "(table)" : out;
}

// The value the context points at, shown after the key (" = 2000"), "" when there is none.
std::string shown_value(const nlohmann::json& table, const std::vector<std::string>& context) {
  const nlohmann::json* at = &table;
  for (const auto& c : context) {
    if (c == "<root>" || c.size() < 2) continue;
    const std::string inner = c.substr(1, c.size() - 2);
    if (at->is_object() && at->contains(inner))
      at = &(*at)[inner];
    else if (at->is_array() && !inner.empty() && inner.find_first_not_of("0123456789") == std::string::npos &&
             std::stoul(inner) < at->size())
      at = &(*at)[std::stoul(inner)];
    else
      return "";
  }
  if (at->is_object() || at->is_array() || at == &table) return "";
  std::string text = at->dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  if (text.size() > 80) text = text.substr(0, 80) + "...";
  return " = " + text;
}

// An environment string as the JSON value of its key's type; text that is not one stays a string, so
// the schema names the key and the value it refuses (pydantic reads FGC_* variables the same way).
nlohmann::json env_value(const std::string& text, config_model::KeyType type) {
  using config_model::KeyType;
  if (type == KeyType::kInteger) {
    char* end = nullptr;
    errno = 0;
    const long long x = std::strtoll(text.c_str(), &end, 10);
    if (!text.empty() && *end == '\0' && errno == 0) return static_cast<std::int64_t>(x);
  } else if (type == KeyType::kNumber) {
    char* end = nullptr;
    const double x = std::strtod(text.c_str(), &end);
    if (!text.empty() && *end == '\0') return x;
  } else if (type == KeyType::kBoolean) {
    std::string t = text;
    for (auto& ch : t) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    if (t == "1" || t == "true" || t == "t" || t == "yes" || t == "y" || t == "on") return true;
    if (t == "0" || t == "false" || t == "f" || t == "no" || t == "n" || t == "off") return false;
  }
  return text;
}

}  // namespace

nlohmann::json with_env_overrides(nlohmann::json document, const Env& env) {
  for (const auto& o : config_model::kEnvOverrides) {
    const auto it = env.find(o.name);
    if (it == env.end()) continue;
    if (!document.contains(o.table) || !document[o.table].is_object()) document[o.table] = nlohmann::json::object();
    document[o.table][o.key] = env_value(it->second, o.type);
  }
  return document;
}

nlohmann::json toml_file_to_json(const std::string& path) {
  try {
    return to_json(toml::parse(path));
  } catch (const toml::syntax_error& e) {
    throw ConfigError(std::string("config: TOML syntax error: ") + e.what());
  } catch (const std::exception& e) {
    throw ConfigError("config: cannot read " + path + ": " + e.what());
  }
}

nlohmann::json toml_text_to_json(const std::string& text) {
  std::istringstream in(text);
  try {
    return to_json(toml::parse(in, "<text>"));
  } catch (const std::exception& e) {
    throw ConfigError(std::string("config: TOML syntax error: ") + e.what());
  }
}

std::string config_schema_dir(const nlohmann::json& document, const Env& env) {
  std::string dir = "schemas";
  const auto svc = document.find("camera_service");
  if (svc != document.end() && svc->is_object()) {
    const auto it = svc->find("schema_dir");
    if (it != svc->end() && it->is_string() && !it->get<std::string>().empty()) dir = it->get<std::string>();
  }
  const auto e = env.find("FGC_CAMERA_SERVICE__SCHEMA_DIR");
  if (e != env.end() && !e->second.empty()) dir = e->second;
  return std::filesystem::absolute(dir).lexically_normal().string();
}

std::vector<std::string> config_schema_problems(const nlohmann::json& document, const std::string& schema_dir) {
  std::vector<std::string> out;
  for (const auto& table : config_tables()) {
    std::string file = schema_dir;
    file.append("/config/").append(table).append(".json");
    std::unique_ptr<LoadedSchema> schema;
    try {
      schema = std::make_unique<LoadedSchema>(file);
    } catch (const SchemaError& e) {
      throw ConfigError(std::string("config: cannot load the config schema: ") + e.what() +
                        " (camera_service.schema_dir)");
    }
    const auto it = document.find(table);
    // a table left out takes its defaults; [camera_service] has required keys, so its absence is a problem
    const nlohmann::json value = it != document.end() ? *it : nlohmann::json::object();
    std::set<std::string> seen;  // valijson repeats a problem for every enclosing value
    for (const auto& p : schema->problems(value)) {
      // the enclosing "Failed to validate item #n" lines add nothing to the leaf problem they wrap
      if (p.description.rfind("Failed to validate", 0) == 0) continue;
      const std::string line =
          "[" + table + "] " + key_path(p.context) + shown_value(value, p.context) + ": " + p.description;
      if (seen.insert(line).second) out.push_back(line);
    }
  }
  return out;
}

Config load_validated_config(const std::string& path, const Env& env) {
  // the overrides go into the document first: the schema checks what the service will run with
  const nlohmann::json document = with_env_overrides(toml_file_to_json(path), env);
  auto problems = config_schema_problems(document, config_schema_dir(document, env));
  for (auto& p : problems) {  // a value an override wrote names the variable that set it
    for (const auto& o : config_model::kEnvOverrides) {
      const std::string at = "[" + std::string(o.table) + "] " + o.key;
      const auto it = env.find(o.name);
      if (it != env.end() && p.rfind(at, 0) == 0 &&
          (p.size() == at.size() || p[at.size()] == ' ' || p[at.size()] == ':'))
        p += std::string(" (from ") + o.name +
             (std::string(o.key) == "password" ? std::string(")") : " = \"" + it->second + "\")");
    }
  }
  if (!problems.empty()) {
    std::string text = "config: " + std::to_string(problems.size()) + " problem(s) against schemas/config:";
    for (const auto& p : problems) text += "\n  " + p;
    throw ConfigError(text);
  }
  return load_config(path, env);  // the checks a schema cannot state (unique labels, files that must exist, ...)
}

}  // namespace fgc
