// Purpose: the validation pipeline of every incoming message (size, strict JSON, envelope schema, a
// real instant, type, data schema, ranges, age), turning a trigger message into a typed Trigger or a
// rejection with its fgc.error code. Pure: no clock, no I/O (the caller passes now).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "generated/registry.hpp"
#include "schema_registry.hpp"

namespace fgc {

inline constexpr std::size_t kMaxMessageBytes = registry::kMaxPayloadBytes;
// Deeper JSON is refused while parsing, before a deep value is built (destroying a deep nlohmann value
// recurses, and 20,000 levels overflow the stack); an envelope needs 3 levels, a trigger 4.
inline constexpr std::size_t kMaxJsonDepth = registry::kMaxJsonDepth;
// 9999-12-31T23:59:59.999Z: the last instant an RFC 3339 time can name.
inline constexpr std::int64_t kMaxUnixMs = 253402300799999;

struct Trigger {
  std::string capture_id;
  std::int64_t unix_ms = 0;
  double yaw_deg = 0.0;
  double pitch_deg = 0.0;
  std::vector<std::string> labels;  // empty: every online camera
  std::string event_id;
  std::int64_t event_ms = 0;  // the envelope's time
};

struct Rejection {
  const char* code = nullptr;  // one of registry::error_code (input.too_large, input.malformed_json, ...)
  std::string message;
};

struct InboundResult {
  std::optional<Trigger> trigger;
  std::optional<Rejection> rejection;
};

struct InboundContext {
  std::int64_t now_ms = 0;  // wall clock, for the age check
  // [camera_service] trigger_max_age_ms; the default is the registry's expiry of a trigger
  std::int64_t max_age_ms = std::int64_t{registry::event::kCameraTrigger.expiry_s} * 1000;
  bool retained = false;  // the MQTT retain flag of the delivery
};

// Strict JSON, the limits of docs/events.md that fgc_common.schemas applies too: UTF-8 (input.not_utf8,
// also a \u escape of a lone surrogate), at most kMaxJsonDepth levels (input.too_deep), no duplicate
// keys (input.duplicate_key), no integer beyond int64 (nlohmann would silently make a double of it) and
// no number overflowing a double (input.number_out_of_range), no NaN/Infinity (input.malformed_json).
// Returns the rejection or nullopt.
std::optional<Rejection> parse_strict_json(const char* text, std::size_t size, nlohmann::json& out);

InboundResult parse_trigger_message(const void* payload, std::size_t size, const SchemaRegistry& schemas,
                                    const InboundContext& context);

}  // namespace fgc
