#include "log.hpp"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <mutex>

#include <nlohmann/json.hpp>

namespace fgc::log {
namespace {
std::atomic<int> g_level{static_cast<int>(Level::info)};
std::atomic<bool> g_json{false};
std::mutex g_mutex;

const char* level_name(Level l) {
  switch (l) {
    case Level::debug: return "DEBUG";
    case Level::info: return "INFO";
    case Level::warning: return "WARNING";
    case Level::error: return "ERROR";
  }
  return "INFO";
}

// Python's logging asctime: local time, "2026-12-13 21:50:54,123".
std::string asctime_text(long long unix_ms) {
  const auto secs = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  localtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02d %02d:%02d:%02d,%03d", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(unix_ms % 1000));
  return buf;
}

// fgc_common.clock.rfc3339_ms: UTC, "2026-12-13T21:50:54.123Z".
std::string rfc3339_text(long long unix_ms) {
  const auto secs = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(unix_ms % 1000));
  return buf;
}
}  // namespace

void configure(Level level, bool json_format) {
  g_level = static_cast<int>(level);
  g_json = json_format;
}

bool parse_level(const std::string& text, Level& out) {
  if (text == "DEBUG")
    out = Level::debug;
  else if (text == "INFO")
    out = Level::info;
  else if (text == "WARNING")
    out = Level::warning;
  else if (text == "ERROR")
    out = Level::error;
  else
    return false;
  return true;
}

bool enabled(Level level) { return static_cast<int>(level) >= g_level.load(); }

std::string format_line(Level level, const char* module, const std::string& message, const Fields& fields,
                        bool json_format, long long unix_ms) {
  const std::string logger = std::string("fgc.camera_service.") + module;
  if (json_format) {
    nlohmann::ordered_json j = {
        {"time", rfc3339_text(unix_ms)}, {"level", level_name(level)}, {"logger", logger}, {"msg", message}};
    for (const auto& [k, v] : fields) j[k] = v;
    return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  }
  std::string line = asctime_text(unix_ms) + " " + level_name(level) + " " + logger + ": " + message;
  for (const auto& [k, v] : fields) line.append(" ").append(k).append("=").append(v);
  return line;
}

void write(Level level, const char* module, const std::string& message, const Fields& fields) {
  using namespace std::chrono;
  const long long ms = duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
  const std::string line = format_line(level, module, message, fields, g_json.load(), ms);
  std::lock_guard<std::mutex> lock(g_mutex);
  std::fprintf(stderr, "%s\n", line.c_str());
  std::fflush(stderr);
}

}  // namespace fgc::log
