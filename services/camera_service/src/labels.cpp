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

bool is_valid_label(const std::string& label, std::string* why) {
  if (!safe_chars(label, registry::kLabelMaxLen)) {
    if (why != nullptr) *why = "must match [A-Za-z0-9_-]{1," + std::to_string(registry::kLabelMaxLen) + "}";
    return false;
  }
  if (label == registry::kLabelReserved) {
    if (why != nullptr)
      *why = "'" + label + "' is reserved (it would collide with the trigger topic fgc/<rig>/camera/cmd/...)";
    return false;
  }
  return true;
}

bool is_valid_capture_id(const std::string& id) { return safe_chars(id, registry::kCaptureIdMaxLen); }

}  // namespace fgc
