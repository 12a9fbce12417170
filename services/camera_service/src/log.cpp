// Purpose: implementation of the leveled stderr logger (text or JSON lines).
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

std::string now_text() {
  using namespace std::chrono;
  const auto now = system_clock::now();
  const auto ms = duration_cast<milliseconds>(now.time_since_epoch()).count();
  const std::time_t secs = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms % 1000));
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

void write(Level level, const char* module, const std::string& message) {
  std::string line;
  if (g_json) {
    nlohmann::json j = {{"time", now_text()},
                        {"level", level_name(level)},
                        {"logger", std::string("camera_service.") + module},
                        {"message", message}};
    line = j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  } else {
    line = now_text() + " " + level_name(level) + " camera_service." + module + ": " + message;
  }
  std::lock_guard<std::mutex> lock(g_mutex);
  std::fprintf(stderr, "%s\n", line.c_str());
  std::fflush(stderr);
}

}  // namespace fgc::log
