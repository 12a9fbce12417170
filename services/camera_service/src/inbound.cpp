// Purpose: implementation of the incoming-message validation pipeline.
#include "inbound.hpp"

#include <nlohmann/json.hpp>

#include "events.hpp"

namespace fgc {

InboundResult parse_trigger_message(const void* payload, std::size_t size, const SchemaRegistry& schemas) {
  InboundResult r;
  auto reject = [&](const char* code, const std::string& msg) {
    r.rejection = Rejection{code, msg};
    return r;
  };
  if (size > kMaxMessageBytes)
    return reject(error_code::kInputTooLarge, "message of " + std::to_string(size) + " bytes exceeds the limit of " +
                                                  std::to_string(kMaxMessageBytes));
  if (size == 0 || payload == nullptr) return reject(error_code::kInputMalformedJson, "empty message");
  const char* p = static_cast<const char*>(payload);
  nlohmann::json j;
  try {
    // nlohmann rejects NaN/Infinity tokens (not JSON) and numbers that overflow a double.
    j = nlohmann::json::parse(p, p + size);
  } catch (const std::exception& e) {
    return reject(error_code::kInputMalformedJson, e.what());
  }
  std::string err = schemas.validate_envelope(j);
  if (!err.empty()) return reject(error_code::kInputInvalidEnvelope, err);
  const std::string type = j["type"].get<std::string>();
  if (type != event::kCameraTrigger.type)
    return reject(error_code::kInputUnexpectedType, "type " + type + " is not " + event::kCameraTrigger.type);
  const auto& data = j["data"];
  err = schemas.validate_data(type, data);
  if (!err.empty()) return reject(error_code::kInputInvalidData, err);
  Trigger t;
  t.capture_id = data["capture_id"].get<std::string>();
  t.unix_ms = data["unix_ms"].get<std::int64_t>();
  t.yaw_deg = data["yaw_deg"].get<double>();
  t.pitch_deg = data["pitch_deg"].get<double>();
  if (data.contains("labels"))
    for (const auto& l : data["labels"]) t.labels.push_back(l.get<std::string>());
  t.event_id = j["id"].get<std::string>();
  r.trigger = std::move(t);
  return r;
}

}  // namespace fgc
