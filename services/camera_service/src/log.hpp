// Purpose: the leveled logger of every camera-service module, in the project's one log format (the
// same as fgc_common.logs): text `2026-12-13 21:50:54,123 INFO fgc.camera_service.<module>: message
// key=value` or one JSON object a line `{"time", "level", "logger", "msg", ...fields}`, on stderr.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace fgc::log {

enum class Level { debug = 10, info = 20, warning = 30, error = 40 };

// Extra key=value pairs of one line (Python's `extra=`).
using Fields = std::vector<std::pair<std::string, std::string>>;

// Configure once at start (before threads start); later calls are allowed but not synchronised with writers.
void configure(Level level, bool json_format);
bool parse_level(const std::string& text, Level& out);
bool enabled(Level level);

// The line as written (without the newline); `module` names the emitting file's concern (e.g. "settings").
std::string format_line(Level level, const char* module, const std::string& message, const Fields& fields,
                        bool json_format, long long unix_ms);
// Writes one line to stderr; thread safe.
void write(Level level, const char* module, const std::string& message, const Fields& fields = {});

inline void debug(const char* m, const std::string& s, const Fields& f = {}) {
  if (enabled(Level::debug)) write(Level::debug, m, s, f);
}
inline void info(const char* m, const std::string& s, const Fields& f = {}) {
  if (enabled(Level::info)) write(Level::info, m, s, f);
}
inline void warning(const char* m, const std::string& s, const Fields& f = {}) {
  if (enabled(Level::warning)) write(Level::warning, m, s, f);
}
inline void error(const char* m, const std::string& s, const Fields& f = {}) { write(Level::error, m, s, f); }

}  // namespace fgc::log
