// Purpose: a tiny leveled logger (text or one-JSON-object-a-line) shared by every module of the camera-service.
#pragma once

#include <string>

namespace fgc::log {

enum class Level { debug = 10, info = 20, warning = 30, error = 40 };

// Configure once at start (before threads start); later calls are allowed but not synchronised with writers.
void configure(Level level, bool json_format);
bool parse_level(const std::string& text, Level& out);
bool enabled(Level level);

// Writes one line to stderr; thread safe. `module` names the emitting file's concern (e.g. "settings").
void write(Level level, const char* module, const std::string& message);

inline void debug(const char* m, const std::string& s) {
  if (enabled(Level::debug)) write(Level::debug, m, s);
}
inline void info(const char* m, const std::string& s) {
  if (enabled(Level::info)) write(Level::info, m, s);
}
inline void warning(const char* m, const std::string& s) {
  if (enabled(Level::warning)) write(Level::warning, m, s);
}
inline void error(const char* m, const std::string& s) { write(Level::error, m, s); }

}  // namespace fgc::log
