// Purpose: property test of the inbound parser: many generated inputs (mutated valid triggers, random
// bytes, deep and wide JSON, hostile numbers and strings). Every one ends in a trigger or a rejection
// with a registered code and a message — no crash, no exception, no silent drop. The ASan/UBSan build
// runs the same cases.
#include <gtest/gtest.h>

#include <map>
#include <random>
#include <string>
#include <vector>

#include "events.hpp"
#include "inbound.hpp"

namespace {
const fgc::SchemaRegistry& schemas() {
  static fgc::SchemaRegistry r(FGC_SCHEMA_DIR);
  return r;
}

const std::vector<std::string>& fragments() {
  static const std::vector<std::string> f = {"{",
                                             "}",
                                             "[",
                                             "]",
                                             ",",
                                             ":",
                                             "\"",
                                             "\\",
                                             "\\u0000",
                                             "\\ud800",
                                             "null",
                                             "true",
                                             "NaN",
                                             "Infinity",
                                             "-",
                                             "1e999",
                                             "18446744073709551616",
                                             "9223372036854775808",
                                             "-9223372036854775809",
                                             "0.0",
                                             "1e-400",
                                             "\xff",
                                             "\xc3\x28",
                                             "\xed\xa0\x80",
                                             "\xf4\x90\x80\x80",
                                             "\"capture_id\"",
                                             "\"unix_ms\"",
                                             "\"type\"",
                                             "\"time\"",
                                             "\"2026-13-01T00:00:00.000Z\"",
                                             "\"0000-01-01T00:00:00.000Z\"",
                                             "\"labels\"",
                                             "\"fgc.motor.cmd.v1\"",
                                             std::string(64, '['),
                                             std::string(64, '{'),
                                             std::string(1, '\0'),
                                             "\n",
                                             " "};
  return f;
}

std::string mutate(std::string s, std::mt19937_64& rng) {
  const int edits = 1 + static_cast<int>(rng() % 4);
  for (int i = 0; i < edits; ++i) {
    const std::size_t at = s.empty() ? 0 : rng() % (s.size() + 1);
    switch (rng() % 5) {
      case 0:  // flip a byte
        if (!s.empty()) s[at % s.size()] = static_cast<char>(rng() & 0xff);
        break;
      case 1:  // insert a hostile fragment
        s.insert(at, fragments()[rng() % fragments().size()]);
        break;
      case 2:  // delete a run
        if (!s.empty()) s.erase(at % s.size(), 1 + rng() % 8);
        break;
      case 3:  // truncate
        s.resize(at);
        break;
      default:  // duplicate a slice (duplicate keys, repeated members)
        if (!s.empty()) {
          const std::size_t from = rng() % s.size();
          s.insert(at, s.substr(from, 1 + rng() % 24));
        }
    }
  }
  return s;
}

std::string generated(std::mt19937_64& rng, const std::string& valid) {
  switch (rng() % 6) {
    case 0: {  // random bytes
      std::string s(rng() % 256, '\0');
      for (auto& c : s) c = static_cast<char>(rng() & 0xff);
      return s;
    }
    case 1: {  // deep nesting of random shape
      const std::size_t depth = 1 + rng() % 3000;
      std::string open, close;
      for (std::size_t i = 0; i < depth; ++i) {
        const bool obj = rng() % 2 == 0;
        open += obj ? "{\"k\":" : "[";
        close.insert(close.begin(), obj ? '}' : ']');
      }
      return open + "1" + close;
    }
    case 2: {  // around the size limit
      const std::size_t n = fgc::kMaxMessageBytes - 2 + rng() % 5;
      std::string s = valid;
      if (s.size() < n) s += std::string(n - s.size(), ' ');
      return s;
    }
    default: return mutate(valid, rng);
  }
}
}  // namespace

TEST(InboundProperty, EveryInputEndsInATriggerOrARegisteredRejection) {
  fgc::EnvelopeFactory f("fgc/rig1/scheduler");
  const std::string valid = f.make(fgc::event::kCameraTrigger, {{"capture_id", "cap-1"},
                                                                {"unix_ms", 1797130237584},
                                                                {"yaw_deg", 12.5},
                                                                {"pitch_deg", -3.0},
                                                                {"labels", {"cam0", "cam1"}}})
                                .dump();
  std::mt19937_64 rng(20261213);
  constexpr int kCases = 10000;
  int triggers = 0, rejects = 0;
  std::map<std::string, int> by_code;
  for (int i = 0; i < kCases; ++i) {
    const std::string input = generated(rng, valid);
    fgc::InboundResult r;
    ASSERT_NO_THROW(r = fgc::parse_trigger_message(input.data(), input.size(), schemas(),
                                                   {fgc::now_unix_ms(), 5000, rng() % 50 == 0}))
        << "case " << i;
    ASSERT_NE(r.trigger.has_value(), r.rejection.has_value()) << "case " << i;
    if (r.trigger) {
      ++triggers;
      EXPECT_FALSE(r.trigger->capture_id.empty());
      continue;
    }
    ++rejects;
    ASSERT_NE(r.rejection->code, nullptr);
    EXPECT_TRUE(fgc::is_registered_error_code(r.rejection->code)) << r.rejection->code;
    EXPECT_FALSE(r.rejection->message.empty()) << "case " << i;
    ++by_code[r.rejection->code];
    // the error event about it is valid whatever the input held
    const auto err =
        fgc::error_data(r.rejection->code, r.rejection->message, "t", input, static_cast<std::int64_t>(input.size()));
    ASSERT_EQ(schemas().validate_message(
                  f.make(fgc::event::kError, err).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace)),
              "")
        << "case " << i;
  }
  EXPECT_GT(triggers, 0);
  EXPECT_GT(rejects, kCases / 2);
  for (const char* c : {"input.malformed_json", "input.too_deep", "input.too_large", "input.retained"})
    EXPECT_GT(by_code[c], 0) << c << " never generated";
  std::string summary;
  for (const auto& [c, n] : by_code) summary += c + "=" + std::to_string(n) + " ";
  std::printf("%d cases: %d triggers, %d rejected: %s\n", kCases, triggers, rejects, summary.c_str());
}
