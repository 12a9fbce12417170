// Purpose: topics from the generated registry and the CloudEvents envelope builder (UUIDv7 ids,
// millisecond UTC time, per-process sequence), plus the fgc.error payload.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "generated/registry.hpp"

namespace fgc {

using ojson = nlohmann::ordered_json;

inline constexpr const char* kServiceName = "camera_service";
inline constexpr const char* kServiceVersion = "0.1.0";

// Every event type, topic template, QoS, retain flag and error code comes from the generated registry
// header (services/fgc_common/registry.py -> `make generate`); nothing here repeats them.
namespace event = registry::event;
namespace error_code = registry::error_code;

// The values of a topic template's placeholders other than {rig}.
struct TopicParams {
  std::string label;    // {label}: a camera label
  std::string service;  // {service}: a service name
};

// Fills a registry topic template ({rig}, {label}, {service}); throws std::logic_error when a
// placeholder the template has is not given (a bug, caught by the unit tests).
std::string format_topic(const char* templ, const std::string& rig, const TopicParams& params = {});
inline std::string topic_of(const registry::EventKind& kind, const std::string& rig, const TopicParams& params = {}) {
  return format_topic(kind.topic, rig, params);
}
// fgc/<rig>/camera_service: the envelope source of everything this service publishes.
std::string source_of(const std::string& rig);
// True when `code` is one of the registry's fgc.error codes.
bool is_registered_error_code(const std::string& code);

std::int64_t now_unix_ms();
std::string format_time_ms(std::int64_t unix_ms);  // 2026-12-13T02:45:40.123Z
// Exactly YYYY-MM-DDTHH:MM:SS.mmmZ naming a real instant (year 0001-9999, month 1-12, a day the month
// has, no second 60, nothing after the Z). False otherwise.
bool parse_time_ms(const std::string& text, std::int64_t& unix_ms);
std::string uuid_v7(std::int64_t unix_ms);

// Builds envelopes; the sequence starts at 1 for each process and is shared by every type it publishes.
class EnvelopeFactory {
 public:
  using Clock = std::function<std::int64_t()>;
  explicit EnvelopeFactory(std::string source, Clock clock = now_unix_ms)
      : source_(std::move(source)), clock_(std::move(clock)) {}

  ojson make(const registry::EventKind& kind, ojson data);
  // sequence 0: a message the broker publishes on our behalf (the last will).
  ojson make_last_will(const registry::EventKind& kind, ojson data);

 private:
  ojson build(const std::string& type, ojson data, std::uint64_t sequence);
  std::string source_;
  Clock clock_;
  std::atomic<std::uint64_t> sequence_{0};
};

// Valid UTF-8, at most max_chars code points (JSON Schema maxLength counts code points).
std::string truncate_utf8(const std::string& bytes, std::size_t max_chars);

// data of an fgc.error.v1 event; `code` is one of registry::error_code; optional fields are left out when empty.
ojson error_data(const char* code, const std::string& message, const std::string& topic = "",
                 const std::string& input = "", std::int64_t input_bytes = -1, const std::string& capture_id = "");

}  // namespace fgc
