// Purpose: the event registry of this service (types, topics) and the CloudEvents envelope builder
// (UUIDv7 ids, millisecond UTC time, per-process sequence).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

namespace fgc {

using ojson = nlohmann::ordered_json;

inline constexpr const char* kServiceName = "camera_service";
inline constexpr const char* kServiceVersion = "0.1.0";

// Every event type this service publishes or consumes, in one place.
namespace event_type {
inline constexpr const char* kServiceStatus = "fgc.service.status.v1";
inline constexpr const char* kCameraStatus = "fgc.camera.status.v1";
inline constexpr const char* kCameraFrame = "fgc.camera.frame.v1";
inline constexpr const char* kError = "fgc.error.v1";
inline constexpr const char* kCameraTrigger = "fgc.camera.trigger.v1";
}  // namespace event_type

// Topic names, built from the rig name once.
class Topics {
 public:
  explicit Topics(std::string rig) : rig_(std::move(rig)) {}
  std::string service_status() const { return "fgc/" + rig_ + "/" + kServiceName + "/status"; }
  std::string camera_status(const std::string& label) const { return "fgc/" + rig_ + "/camera/" + label + "/status"; }
  std::string camera_frame(const std::string& label) const { return "fgc/" + rig_ + "/camera/" + label + "/frame"; }
  std::string error() const { return "fgc/" + rig_ + "/error"; }
  std::string trigger() const { return "fgc/" + rig_ + "/camera/cmd/trigger"; }
  std::string source() const { return "fgc/" + rig_ + "/" + kServiceName; }

 private:
  std::string rig_;
};

std::int64_t now_unix_ms();
std::string format_time_ms(std::int64_t unix_ms);  // 2026-12-13T02:45:40.123Z
std::string uuid_v7(std::int64_t unix_ms);

// Builds envelopes; the sequence starts at 1 for each process and is shared by every type it publishes.
class EnvelopeFactory {
 public:
  using Clock = std::function<std::int64_t()>;
  explicit EnvelopeFactory(std::string source, Clock clock = now_unix_ms)
      : source_(std::move(source)), clock_(std::move(clock)) {}

  ojson make(const std::string& type, ojson data);
  // sequence 0: a message the broker publishes on our behalf (the last will).
  ojson make_last_will(const std::string& type, ojson data);

 private:
  ojson build(const std::string& type, ojson data, std::uint64_t sequence);
  std::string source_;
  Clock clock_;
  std::atomic<std::uint64_t> sequence_{0};
};

// Valid UTF-8, at most max_chars code points (JSON Schema maxLength counts code points).
std::string truncate_utf8(const std::string& bytes, std::size_t max_chars);

// data of an fgc.error.v1 event; optional fields are left out when empty.
ojson error_data(const std::string& code, const std::string& message, const std::string& topic = "",
                 const std::string& input = "", std::int64_t input_bytes = -1, const std::string& capture_id = "");

}  // namespace fgc
