#include "events.hpp"

#include <chrono>
#include <cstdio>
#include <ctime>
#include <mutex>
#include <random>
#include <stdexcept>

namespace fgc {

std::int64_t now_unix_ms() {
  using namespace std::chrono;
  return duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
}

std::string format_time_ms(std::int64_t unix_ms) {
  const std::time_t secs = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(unix_ms % 1000));
  return buf;
}

namespace {
// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's days_from_civil).
std::int64_t days_from_civil(std::int64_t y, unsigned m, unsigned d) {
  y -= m <= 2 ? 1 : 0;
  const std::int64_t era = (y >= 0 ? y : y - 399) / 400;
  const auto yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + static_cast<std::int64_t>(doe) - 719468;
}
bool digits(const std::string& s, std::size_t at, std::size_t n, int& out) {
  out = 0;
  for (std::size_t i = at; i < at + n; ++i) {
    if (s[i] < '0' || s[i] > '9') return false;
    out = out * 10 + (s[i] - '0');
  }
  return true;
}
}  // namespace

bool parse_time_ms(const std::string& s, std::int64_t& unix_ms) {
  if (s.size() != 24 || s[4] != '-' || s[7] != '-' || s[10] != 'T' || s[13] != ':' || s[16] != ':' || s[19] != '.' ||
      s[23] != 'Z')
    return false;
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, se = 0, ms = 0;
  if (!digits(s, 0, 4, y) || !digits(s, 5, 2, mo) || !digits(s, 8, 2, d) || !digits(s, 11, 2, h) ||
      !digits(s, 14, 2, mi) || !digits(s, 17, 2, se) || !digits(s, 20, 3, ms))
    return false;
  static constexpr int kDays[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  if (y < 1 || mo < 1 || mo > 12 || h > 23 || mi > 59 || se > 59) return false;
  const bool leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
  const int month_days = kDays[mo - 1] + (mo == 2 && leap ? 1 : 0);
  if (d < 1 || d > month_days) return false;
  const std::int64_t days = days_from_civil(y, static_cast<unsigned>(mo), static_cast<unsigned>(d));
  unix_ms = ((days * 24 + h) * 60 + mi) * 60000 + static_cast<std::int64_t>(se) * 1000 + ms;
  return true;
}

std::string uuid_v7(std::int64_t unix_ms) {
  // RFC 9562: 48-bit ms timestamp, version 7, 12 random bits, variant 10, 62 random bits.
  static std::mutex mutex;
  static std::mt19937_64 rng{std::random_device{}()};
  std::uint64_t r1, r2;
  {
    std::lock_guard<std::mutex> lock(mutex);
    r1 = rng();
    r2 = rng();
  }
  unsigned char b[16];
  const auto ts = static_cast<std::uint64_t>(unix_ms);
  for (int i = 0; i < 6; ++i) b[i] = static_cast<unsigned char>((ts >> (40 - 8 * i)) & 0xff);
  b[6] = static_cast<unsigned char>(0x70 | (r1 & 0x0f));
  b[7] = static_cast<unsigned char>((r1 >> 8) & 0xff);
  b[8] = static_cast<unsigned char>(0x80 | ((r2 >> 56) & 0x3f));
  for (int i = 9; i < 16; ++i) b[i] = static_cast<unsigned char>((r2 >> (8 * (15 - i))) & 0xff);
  char out[37];
  std::snprintf(out, sizeof out, "%02x%02x%02x%02x-%02x%02x-%02x%02x-%02x%02x-%02x%02x%02x%02x%02x%02x", b[0], b[1],
                b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10], b[11], b[12], b[13], b[14], b[15]);
  return out;
}

ojson EnvelopeFactory::make(const registry::EventKind& kind, ojson data) {
  return build(kind.type, std::move(data), ++sequence_);
}

ojson EnvelopeFactory::make_last_will(const registry::EventKind& kind, ojson data) {
  return build(kind.type, std::move(data), 0);
}

std::string format_topic(const char* templ, const std::string& rig, const TopicParams& params) {
  std::string out;
  const std::string t = templ;
  std::size_t i = 0;
  while (i < t.size()) {
    if (t[i] != '{') {
      out.push_back(t[i++]);
      continue;
    }
    const std::size_t close = t.find('}', i);
    if (close == std::string::npos) throw std::logic_error("unterminated placeholder in topic " + t);
    const std::string name = t.substr(i + 1, close - i - 1);
    const std::string* value = nullptr;
    if (name == "rig")
      value = &rig;
    else if (name == "label")
      value = &params.label;
    else if (name == "service")
      value = &params.service;
    if (value == nullptr || value->empty()) {
      std::string why = "topic ";
      why.append(t).append(" needs a value for {").append(name).append("}");
      throw std::logic_error(why);
    }
    out += *value;
    i = close + 1;
  }
  return out;
}

std::string source_of(const std::string& rig) { return format_topic(registry::kTopicRoot, rig) + "/" + kServiceName; }

bool is_registered_error_code(const std::string& code) {
  for (const char* c : registry::kAllErrorCodes)
    if (code == c) return true;
  return false;
}

ojson EnvelopeFactory::build(const std::string& type, ojson data, std::uint64_t sequence) {
  const std::int64_t ms = clock_();
  ojson e;
  e["specversion"] = "1.0";
  e["id"] = uuid_v7(ms);
  e["source"] = source_;
  e["type"] = type;
  e["time"] = format_time_ms(ms);
  e["datacontenttype"] = "application/json";
  e["dataschema"] = "urn:fgc:schema:" + type;
  e["sequence"] = sequence;
  e["data"] = std::move(data);
  return e;
}

std::string truncate_utf8(const std::string& bytes, std::size_t max_chars) {
  std::string out;
  std::size_t chars = 0;
  std::size_t i = 0;
  const std::size_t n = bytes.size();
  while (i < n && chars < max_chars) {
    const auto c = static_cast<unsigned char>(bytes[i]);
    std::size_t len = 0;
    if (c < 0x80)
      len = 1;
    else if ((c & 0xe0) == 0xc0 && c >= 0xc2)
      len = 2;
    else if ((c & 0xf0) == 0xe0)
      len = 3;
    else if ((c & 0xf8) == 0xf0 && c <= 0xf4)
      len = 4;
    bool ok = len > 0 && i + len <= n;
    for (std::size_t k = 1; ok && k < len; ++k) ok = (static_cast<unsigned char>(bytes[i + k]) & 0xc0) == 0x80;
    if (ok && len == 3) {  // reject overlongs and surrogates
      const auto c1 = static_cast<unsigned char>(bytes[i + 1]);
      ok = !(c == 0xe0 && c1 < 0xa0) && !(c == 0xed && c1 >= 0xa0);
    }
    if (ok && len == 4) {
      const auto c1 = static_cast<unsigned char>(bytes[i + 1]);
      ok = !(c == 0xf0 && c1 < 0x90) && !(c == 0xf4 && c1 >= 0x90);
    }
    if (ok && c >= 0x20) {
      out.append(bytes, i, len);
      i += len;
    } else if (ok) {  // control character: keep as is, JSON escapes it
      out.push_back(static_cast<char>(c));
      i += 1;
    } else {
      out += "\xef\xbf\xbd";  // U+FFFD for each invalid byte
      i += 1;
    }
    ++chars;
  }
  return out;
}

ojson error_data(const char* code, const std::string& message, const std::string& topic, const std::string& input,
                 std::int64_t input_bytes, const std::string& capture_id) {
  ojson d;
  d["service"] = kServiceName;
  d["code"] = code;
  d["message"] = truncate_utf8(message, registry::kErrorMessageChars);
  if (!topic.empty()) d["topic"] = truncate_utf8(topic, registry::kErrorFieldChars);
  if (input_bytes >= 0) {
    d["input"] = truncate_utf8(input, registry::kErrorFieldChars);
    d["input_bytes"] = input_bytes;
  }
  if (!capture_id.empty()) d["capture_id"] = truncate_utf8(capture_id, 64);
  return d;
}

}  // namespace fgc
