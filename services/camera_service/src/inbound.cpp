// A SAX parser, not nlohmann::json::parse: depth, duplicate keys and oversized integers are refused
// while the value is built, before a hostile document can cost stack or memory.
#include "inbound.hpp"

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "events.hpp"

namespace fgc {
namespace {

using json = nlohmann::json;

constexpr int kNumberOverflow = 406;  // nlohmann's out_of_range id for "number overflow parsing"

// Strict UTF-8 (RFC 3629): no overlong forms, no surrogates, nothing above U+10FFFF. Checked on the whole
// payload before parsing, as Python decodes it before json.loads, so both refuse the same bytes.
bool valid_utf8(const unsigned char* s, std::size_t n) {
  std::size_t i = 0;
  while (i < n) {
    const unsigned char c = s[i];
    if (c < 0x80) {
      ++i;
      continue;
    }
    std::size_t len = 0;
    unsigned char lo = 0x80, hi = 0xBF;  // the allowed range of the second byte
    if (c >= 0xC2 && c <= 0xDF) {
      len = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      len = 3;
      if (c == 0xE0) lo = 0xA0;  // overlong
      if (c == 0xED) hi = 0x9F;  // U+D800..U+DFFF
    } else if (c >= 0xF0 && c <= 0xF4) {
      len = 4;
      if (c == 0xF0) lo = 0x90;  // overlong
      if (c == 0xF4) hi = 0x8F;  // above U+10FFFF
    } else {
      return false;
    }
    if (i + len > n || s[i + 1] < lo || s[i + 1] > hi) return false;
    for (std::size_t k = 2; k < len; ++k)
      if (s[i + k] < 0x80 || s[i + k] > 0xBF) return false;
    i += len;
  }
  return true;
}

// Builds the DOM like nlohmann's own SAX DOM parser, but refuses what JSON allows and this service must
// not take. Parsing stops at the first refusal.
class StrictDomBuilder {
 public:
  explicit StrictDomBuilder(json& root) : root_(root) {}

  bool null() { return add(nullptr); }
  bool boolean(bool v) { return add(v); }
  bool number_integer(json::number_integer_t v) { return add(v); }
  bool number_unsigned(json::number_unsigned_t v) {
    // what this code holds is int64 (unix_ms, sequence, counts): above it, refuse rather than wrap
    if (v > static_cast<json::number_unsigned_t>(std::numeric_limits<std::int64_t>::max()))
      return refuse(error_code::kInputNumberOutOfRange, std::to_string(v) + " does not fit in a signed 64-bit integer");
    return add(v);
  }
  bool number_float(json::number_float_t v, const std::string& text) {
    // An integer literal that does not fit 64 bits reaches here as a double: refuse it, never round it.
    if (text.find_first_of(".eE") == std::string::npos)
      return refuse(error_code::kInputNumberOutOfRange,
                    "integer " + truncate_utf8(text, 40) + " does not fit in 64 bits");
    return add(v);
  }
  bool string(std::string& v) { return add(std::move(v)); }
  bool binary(json::binary_t&) { return refuse(error_code::kInputMalformedJson, "binary value"); }
  bool start_object(std::size_t) { return open(json::object()); }
  bool end_object() { return close(); }
  bool start_array(std::size_t) { return open(json::array()); }
  bool end_array() { return close(); }
  bool key(std::string& k) {
    if (stack_.back()->contains(k))
      return refuse(error_code::kInputDuplicateKey, "duplicate key \"" + truncate_utf8(k, 64) + "\"");
    key_ = std::move(k);
    return true;
  }
  bool parse_error(std::size_t, const std::string& token, const nlohmann::detail::exception& e) {
    // An integer literal too long even for a double lands here: it is a number out of range, not bad JSON.
    if (!token.empty() && token.find_first_not_of("-0123456789") == std::string::npos &&
        token.find_first_of("0123456789") != std::string::npos)
      return refuse(error_code::kInputNumberOutOfRange,
                    "integer " + truncate_utf8(token, 40) + "... does not fit in 64 bits");
    // 406: a number that overflows a double (1e999), as Python's parser reports it
    if (e.id == kNumberOverflow)
      return refuse(error_code::kInputNumberOutOfRange, "number " + truncate_utf8(token, 40) + " is out of range");
    // a \u escape of a lone surrogate cannot be UTF-8 (the bytes were checked before parsing)
    const std::string what = e.what();
    if (what.find("surrogate") != std::string::npos) return refuse(error_code::kInputNotUtf8, what);
    // NaN/Infinity are no JSON tokens: reported here
    return refuse(error_code::kInputMalformedJson, what);
  }

  const std::optional<Rejection>& rejection() const { return rejection_; }

 private:
  template <typename V>
  json* place(V&& v) {
    if (stack_.empty()) {
      root_ = json(std::forward<V>(v));
      return &root_;
    }
    json& parent = *stack_.back();
    if (parent.is_array()) {
      parent.push_back(json(std::forward<V>(v)));
      return &parent.back();
    }
    json& slot = parent[key_];
    slot = json(std::forward<V>(v));
    return &slot;
  }
  template <typename V>
  bool add(V&& v) {
    place(std::forward<V>(v));
    return true;
  }
  bool open(json container) {
    if (stack_.size() >= kMaxJsonDepth)
      return refuse(error_code::kInputTooDeep, "nested deeper than " + std::to_string(kMaxJsonDepth) + " levels");
    stack_.push_back(place(std::move(container)));
    return true;
  }
  bool close() {
    stack_.pop_back();
    return true;
  }
  bool refuse(const char* code, std::string message) {
    if (!rejection_) rejection_ = Rejection{code, std::move(message)};
    return false;
  }

  json& root_;
  std::vector<json*> stack_;
  std::string key_;
  std::optional<Rejection> rejection_;
};

}  // namespace

std::optional<Rejection> parse_strict_json(const char* text, std::size_t size, json& out) {
  if (!valid_utf8(reinterpret_cast<const unsigned char*>(text), size))
    return Rejection{error_code::kInputNotUtf8, "payload is not UTF-8"};
  StrictDomBuilder builder(out);
  bool ok = false;
  try {
    ok = json::sax_parse(text, text + size, &builder, json::input_format_t::json, true);
  } catch (const std::exception& e) {  // nlohmann reports through the SAX; anything else is still a reject
    return Rejection{error_code::kInputMalformedJson, e.what()};
  }
  if (builder.rejection()) {
    out = nullptr;  // at most kMaxJsonDepth levels: destroying it is shallow
    return builder.rejection();
  }
  if (!ok) return Rejection{error_code::kInputMalformedJson, "not a JSON document"};
  return std::nullopt;
}

InboundResult parse_trigger_message(const void* payload, std::size_t size, const SchemaRegistry& schemas,
                                    const InboundContext& context) {
  InboundResult r;
  auto reject = [&](const char* code, const std::string& msg) {
    r.rejection = Rejection{code, msg};
    return r;
  };
  if (size > kMaxMessageBytes)
    return reject(error_code::kInputTooLarge, "message of " + std::to_string(size) + " bytes exceeds the limit of " +
                                                  std::to_string(kMaxMessageBytes));
  // A retained copy of a command is never acted on, whatever it holds.
  if (context.retained) return reject(error_code::kInputRetained, "a retained message on the trigger topic");
  if (size == 0 || payload == nullptr) return reject(error_code::kInputMalformedJson, "empty message");
  json j;
  if (auto bad = parse_strict_json(static_cast<const char*>(payload), size, j)) {
    r.rejection = std::move(bad);
    return r;
  }
  std::string err = schemas.validate_envelope(j);
  if (!err.empty()) return reject(error_code::kInputInvalidEnvelope, err);
  const std::string type = j["type"].get<std::string>();
  if (!schemas.has_type(type)) return reject(error_code::kInputUnknownType, "no schema for type " + type);
  // as the Python consumers do (fgc_common.schemas): the dataschema names the type's own schema
  const std::string dataschema = j["dataschema"].get<std::string>();
  if (dataschema != "urn:fgc:schema:" + type)
    return reject(error_code::kInputInvalidEnvelope,
                  "envelope: dataschema " + truncate_utf8(dataschema, 200) + " does not match type " + type);
  // the envelope's own checks come before the subscription's, in the order of docs/events.md
  std::int64_t event_ms = 0;
  const std::string time = j["time"].get<std::string>();
  if (!parse_time_ms(time, event_ms))
    return reject(error_code::kInputInvalidTime, "time " + truncate_utf8(time, 40) + " is not a real instant");
  if (type != event::kCameraTrigger.type)
    return reject(error_code::kInputUnexpectedType, "type " + type + " is not " + event::kCameraTrigger.type);
  const auto& data = j["data"];
  err = schemas.validate_data(type, data);
  if (!err.empty()) return reject(error_code::kInputInvalidData, err);
  // The schema says integer >= 0; what this code holds is int64 up to the year 9999.
  if (!data["unix_ms"].is_number_integer() ||
      data["unix_ms"].get<json::number_unsigned_t>() > static_cast<json::number_unsigned_t>(kMaxUnixMs))
    return reject(error_code::kInputNumberOutOfRange, "data.unix_ms " + data["unix_ms"].dump() +
                                                          " is beyond 9999-12-31 (" + std::to_string(kMaxUnixMs) + ")");
  // A command is acted on only when it is fresh (the design's "commands expire"): the broker drops what
  // outlived its MQTT message expiry, this checks the envelope's time.
  const std::int64_t age = context.now_ms - event_ms;
  if (age > context.max_age_ms || age < -context.max_age_ms)
    return reject(error_code::kInputExpired, "trigger " + data["capture_id"].get<std::string>() + " is " +
                                                 std::to_string(age) + " ms old (trigger_max_age_ms " +
                                                 std::to_string(context.max_age_ms) + ")");
  Trigger t;
  t.capture_id = data["capture_id"].get<std::string>();
  t.unix_ms = data["unix_ms"].get<std::int64_t>();
  t.yaw_deg = data["yaw_deg"].get<double>();
  t.pitch_deg = data["pitch_deg"].get<double>();
  if (data.contains("labels"))
    for (const auto& l : data["labels"]) t.labels.push_back(l.get<std::string>());
  t.event_id = j["id"].get<std::string>();
  t.event_ms = event_ms;
  r.trigger = std::move(t);
  return r;
}

}  // namespace fgc
