#include "labels.hpp"

#include "generated/registry.hpp"

namespace fgc {
namespace {
bool safe_chars(const std::string& s, std::size_t max_len) {
  if (s.empty() || s.size() > max_len) return false;
  for (const char c : s) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}
}  // namespace

bool is_valid_capture_id(const std::string& id) { return safe_chars(id, registry::kCaptureIdMaxLen); }

}  // namespace fgc
