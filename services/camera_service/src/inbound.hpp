// Purpose: the validation pipeline for every incoming message (size, JSON, envelope schema, type, data
// schema) turning a trigger message into a typed Trigger or a rejection with an fgc.error code.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "schema_registry.hpp"

namespace fgc {

inline constexpr std::size_t kMaxMessageBytes = std::size_t{64} * 1024;

struct Trigger {
  std::string capture_id;
  std::int64_t unix_ms = 0;
  double yaw_deg = 0.0;
  double pitch_deg = 0.0;
  std::vector<std::string> labels;  // empty: every online camera
  std::string event_id;
};

struct Rejection {
  const char* code = nullptr;  // one of registry::error_code (input.too_large, input.malformed_json, ...)
  std::string message;
};

struct InboundResult {
  std::optional<Trigger> trigger;
  std::optional<Rejection> rejection;
};

InboundResult parse_trigger_message(const void* payload, std::size_t size, const SchemaRegistry& schemas);

}  // namespace fgc
