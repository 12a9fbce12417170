#include "config_schema.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <set>
#include <sstream>

#include <toml.hpp>

#include "generated/config_model.hpp"
#include "generated/registry.hpp"
#include "schema_registry.hpp"

namespace fgc {
namespace {

using nlohmann::json;

json to_json(const toml::value& v) {
  if (v.is_table()) {
    json j = json::object();
    for (const auto& [k, x] : v.as_table()) j[k] = to_json(x);
    return j;
  }
  if (v.is_array()) {
    json j = json::array();
    for (const auto& x : v.as_array()) j.push_back(to_json(x));
    return j;
  }
  if (v.is_string()) return v.as_string().str;
  if (v.is_integer()) return v.as_integer();
  if (v.is_floating() && std::isfinite(v.as_floating())) return v.as_floating();
  if (v.is_boolean()) return v.as_boolean();
  std::ostringstream os;  // nan, inf, dates and times: their TOML text (no schema of ours takes one)
  os << v;
  return os.str();
}

// valijson's context entry "[width]" / "[0]" -> "width" / "0"; "" for "<root>"
std::string step(const std::string& c) { return c == "<root>" || c.size() < 2 ? "" : c.substr(1, c.size() - 2); }
bool is_index(const std::string& s) { return !s.empty() && s.find_first_not_of("0123456789") == std::string::npos; }

// ["<root>", "[cameras]", "[0]", "[width]"] -> "cameras[0].width"
std::string key_path(const std::vector<std::string>& context) {
  std::string out;
  for (const auto& c : context) {
    const std::string s = step(c);
    if (s.empty()) continue;
    out += is_index(s) ? "[" + s + "]" : (out.empty() ? "" : ".") + s;
  }
  return out.empty() ? "(table)" : out;
}

// The value the context points at, shown after the key (" = 2000"), "" when there is none.
std::string shown_value(const json& table, const std::vector<std::string>& context) {
  const json* at = &table;
  for (const auto& c : context) {
    const std::string s = step(c);
    if (s.empty()) continue;
    if (at->is_object() && at->contains(s))
      at = &at->at(s);
    else if (at->is_array() && is_index(s) && std::stoul(s) < at->size())
      at = &at->at(std::stoul(s));
    else
      return "";
  }
  if (at == &table || at->is_object()) return "";
  if (at->is_array()) return " = [" + std::to_string(at->size()) + " entries]";
  std::string text = at->dump(-1, ' ', false, json::error_handler_t::replace);
  if (text.size() > 80) text = text.substr(0, 80) + "...";
  return " = " + text;
}

// "#/$defs/X" references followed inside the one schema document
const json* resolved(const json& schema, const json* node) {
  for (int hops = 0; node != nullptr && node->contains("$ref") && hops < 8; ++hops) {
    const std::string ref = node->at("$ref").get<std::string>();
    const std::string prefix = "#/$defs/";
    if (ref.rfind(prefix, 0) != 0 || !schema.contains("$defs") ||
        !schema.at("$defs").contains(ref.substr(prefix.size())))
      return nullptr;
    node = &schema.at("$defs").at(ref.substr(prefix.size()));
  }
  return node;
}

// The schema node that states what the value at the context must be (properties / items), or nullptr.
const json* node_at(const json& schema, const std::vector<std::string>& context) {
  const json* at = &schema;
  for (const auto& c : context) {
    const std::string s = step(c);
    if (s.empty()) continue;
    at = resolved(schema, at);
    if (at == nullptr) return nullptr;
    if (is_index(s) && at->contains("items"))
      at = &at->at("items");
    else if (at->contains("properties") && at->at("properties").contains(s))
      at = &at->at("properties").at(s);
    else
      return nullptr;
  }
  return resolved(schema, at);
}

// What a schema node asks for, in words: "must be an integer in [1, 64]", "must be one of A, B", ...
std::string must_be(const json& n) {
  const std::string type = n.value("type", "");
  if (n.contains("enum")) {
    std::string names;
    for (const auto& e : n.at("enum"))
      names += (names.empty() ? "" : ", ") + (e.is_string() ? e.get<std::string>() : e.dump());
    return "must be one of " + names;
  }
  if (type == "boolean") return "must be true or false";
  if (type == "integer" || type == "number") {
    std::string s = type == "integer" ? "must be an integer" : "must be a finite number";
    if (n.contains("minimum") && n.contains("maximum"))
      s += " in [" + n.at("minimum").dump() + ", " + n.at("maximum").dump() + "]";
    else if (n.contains("minimum"))
      s += " >= " + n.at("minimum").dump();
    return s;
  }
  if (type == "string") {
    std::string s = n.value("minLength", 0) > 0 ? "must be a non-empty string" : "must be a string";
    if (n.contains("maxLength")) s += " of at most " + n.at("maxLength").dump() + " characters";
    if (n.contains("pattern")) s += " matching " + n.at("pattern").get<std::string>();
    if (n.contains("not") && n.at("not").contains("const")) s += "; " + n.at("not").at("const").dump() + " is reserved";
    return s;
  }
  if (type == "array")
    return "must be an array of " + n.value("minItems", json(0)).dump() + " to " +
           n.value("maxItems", json("any")).dump() + " entries";
  if (type == "object") return "must be a table";
  return "";
}

// The property a valijson description names last ("... constraints: 'exposure'."), "" when none.
std::string quoted_name(const std::string& d) {
  const auto end = d.rfind('\'');
  const auto begin = end == std::string::npos || end == 0 ? std::string::npos : d.rfind('\'', end - 1);
  return begin == std::string::npos ? "" : d.substr(begin + 1, end - begin - 1);
}

// One valijson problem as "<key.path>[ = value]: what", in the words of the schema node it broke.
std::string phrase(const json& schema, const json& table, std::vector<std::string> context, const std::string& d) {
  const std::string name = quoted_name(d);
  if (d.rfind("Object contains a property that could not be validated", 0) == 0 && !name.empty()) {
    context.push_back("[" + name + "]");
    return key_path(context) + shown_value(table, context) + ": unknown key";
  }
  if (d.rfind("Missing required property", 0) == 0 && !name.empty()) {
    context.push_back("[" + name + "]");
    return key_path(context) + ": is required";
  }
  const json* node = node_at(schema, context);
  const std::string what = node != nullptr ? must_be(*node) : "";
  return key_path(context) + shown_value(table, context) + ": " + (what.empty() ? d : what);
}

// An environment string as the JSON value of its key's type; text that is not one stays a string, so
// the schema names the key and the value it refuses (pydantic reads FGC_* variables the same way).
json env_value(const std::string& text, config_model::KeyType type) {
  using config_model::KeyType;
  if (type == KeyType::kInteger) {
    char* end = nullptr;
    errno = 0;
    const long long x = std::strtoll(text.c_str(), &end, 10);
    if (!text.empty() && *end == '\0' && errno == 0) return static_cast<std::int64_t>(x);
  } else if (type == KeyType::kNumber) {
    char* end = nullptr;
    const double x = std::strtod(text.c_str(), &end);
    if (!text.empty() && *end == '\0' && std::isfinite(x)) return x;
  } else if (type == KeyType::kBoolean) {
    std::string t = text;
    for (auto& ch : t) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    if (t == "1" || t == "true" || t == "t" || t == "yes" || t == "y" || t == "on") return true;
    if (t == "0" || t == "false" || t == "f" || t == "no" || t == "n" || t == "off") return false;
  }
  return text;
}

}  // namespace

json with_env_overrides(json document, const Env& env) {
  for (const auto& [name, text] : env) {
    const config_model::EnvOverride* o = nullptr;
    for (const auto& x : config_model::kEnvOverrides)
      if (name == x.name) o = &x;
    if (o == nullptr) throw ConfigError("config: unknown environment override " + name);
    if (!document.contains(o->table) || !document[o->table].is_object()) document[o->table] = json::object();
    document[o->table][o->key] = env_value(text, o->type);
  }
  return document;
}

json toml_file_to_json(const std::string& path) {
  try {
    return to_json(toml::parse(path));
  } catch (const toml::syntax_error& e) {
    throw ConfigError(std::string("config: TOML syntax error: ") + e.what());
  } catch (const std::exception& e) {
    throw ConfigError("config: cannot read " + path + ": " + e.what());
  }
}

json toml_text_to_json(const std::string& text, const std::string& origin) {
  std::istringstream in(text);
  try {
    return to_json(toml::parse(in, origin));
  } catch (const std::exception& e) {
    throw ConfigError(std::string("config: TOML syntax error: ") + e.what());
  }
}

std::vector<std::string> config_schema_problems(const json& document, const Env& env) {
  std::vector<std::string> out;
  for (const char* table : registry::kConfigTables) {
    const config_model::TableSchema* text = nullptr;
    for (const auto& s : config_model::kSchemas)
      if (std::string(s.table) == table) text = &s;
    if (text == nullptr) throw ConfigError(std::string("config: no generated schema for [") + table + "]");
    const json schema = json::parse(text->text);
    const LoadedSchema validator(schema, std::string("config/") + table + ".json");
    const auto it = document.find(table);
    // a table left out takes its defaults; [camera_service] has required keys, so its absence is a problem
    const json value = it != document.end() ? *it : json::object();
    std::set<std::string> seen;  // valijson repeats a problem for every enclosing value
    for (const auto& p : validator.problems(value)) {
      // the enclosing "Failed to validate item #n" lines add nothing to the leaf problem they wrap
      if (p.description.rfind("Failed to validate", 0) == 0) continue;
      std::string line = "[" + std::string(table) + "] " + phrase(schema, value, p.context, p.description);
      for (const auto& o : config_model::kEnvOverrides) {  // a value an override wrote names the variable
        const std::string at = "[" + std::string(o.table) + "] " + o.key;
        const auto e = env.find(o.name);
        if (e != env.end() && line.rfind(at, 0) == 0 && (line[at.size()] == ' ' || line[at.size()] == ':'))
          line += std::string(" (from ") + o.name +
                  (std::string(o.key) == "password" ? std::string(")") : " = \"" + e->second + "\")");
      }
      if (seen.insert(line).second) out.push_back(line);
    }
  }
  return out;
}

}  // namespace fgc
