// Purpose: unit tests of incoming-message validation: every input class of issue 8 §1 (size, depth,
// duplicate keys, UTF-8, unreal instants, oversized integers, NaN/Infinity, types, retained, age).
#include <gtest/gtest.h>

#include "events.hpp"
#include "inbound.hpp"

namespace {
const fgc::SchemaRegistry& schemas() {
  static fgc::SchemaRegistry r(FGC_SCHEMA_DIR);
  return r;
}
std::string trigger_text(fgc::ojson data, const fgc::registry::EventKind& kind = fgc::event::kCameraTrigger) {
  fgc::EnvelopeFactory f("fgc/rig1/scheduler");
  return f.make(kind, std::move(data)).dump();
}
fgc::InboundResult parse(const std::string& s, bool retained = false) {
  return fgc::parse_trigger_message(s.data(), s.size(), schemas(), {fgc::now_unix_ms(), 5000, retained});
}
std::string code(const std::string& s, bool retained = false) {
  const auto r = parse(s, retained);
  return r.rejection ? r.rejection->code : "";
}
}  // namespace

TEST(Inbound, ValidTriggerIsParsed) {
  const auto r = parse(trigger_text({{"capture_id", "c-7"},
                                     {"unix_ms", 1700000000000},
                                     {"yaw_deg", 12.5},
                                     {"pitch_deg", -3},
                                     {"labels", {"cam0", "cam2"}},
                                     {"grid_index", 3}}));
  ASSERT_TRUE(r.trigger) << (r.rejection ? r.rejection->message : "");
  EXPECT_EQ(r.trigger->capture_id, "c-7");
  EXPECT_EQ(r.trigger->unix_ms, 1700000000000);
  EXPECT_DOUBLE_EQ(r.trigger->yaw_deg, 12.5);
  EXPECT_DOUBLE_EQ(r.trigger->pitch_deg, -3.0);
  EXPECT_EQ(r.trigger->labels, (std::vector<std::string>{"cam0", "cam2"}));
}

TEST(Inbound, Rejections) {
  EXPECT_EQ(code("{not json"), "input.malformed_json");
  EXPECT_EQ(code(""), "input.malformed_json");
  const std::string good = trigger_text({{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}});
  std::string nan = good;
  nan.replace(nan.find("\"yaw_deg\":0.0"), 13, "\"yaw_deg\":NaN");
  EXPECT_EQ(code(nan), "input.malformed_json") << nan;
  std::string inf = good;
  inf.replace(inf.find("\"yaw_deg\":0.0"), 13, "\"yaw_deg\":Infinity");
  EXPECT_EQ(code(inf), "input.malformed_json");
  std::string huge = good;
  huge.replace(huge.find("\"yaw_deg\":0.0"), 13, "\"yaw_deg\":1e999");
  EXPECT_EQ(code(huge), "input.number_out_of_range");  // a number that overflows a double, as in Python
  EXPECT_EQ(code(std::string(fgc::kMaxMessageBytes + 1, ' ')), "input.too_large");
  EXPECT_EQ(code("[1,2]"), "input.invalid_envelope");
  EXPECT_EQ(code("{\"specversion\":\"1.0\"}"), "input.invalid_envelope");
  EXPECT_EQ(code(trigger_text({{"capture_id", "c"}}, fgc::event::kMotorCmd)), "input.unexpected_type");
  EXPECT_EQ(code(trigger_text({{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", 0.0}})), "input.invalid_data");
  EXPECT_EQ(code(trigger_text({{"capture_id", "../x"}, {"unix_ms", 1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}})),
            "input.invalid_data");
  EXPECT_EQ(code(trigger_text({{"capture_id", "c"}, {"unix_ms", -1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}})),
            "input.invalid_data");
  EXPECT_EQ(code(trigger_text({{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", "0"}, {"pitch_deg", 0.0}})),
            "input.invalid_data");
  EXPECT_EQ(code(trigger_text({{"capture_id", "c"},
                               {"unix_ms", 1},
                               {"yaw_deg", 0.0},
                               {"pitch_deg", 0.0},
                               {"labels", {"a", "b", "c", "d", "e"}}})),
            "input.invalid_data");
}

TEST(Inbound, ExactlyTheLimitIsAccepted) {
  std::string good = trigger_text({{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}});
  good += std::string(fgc::kMaxMessageBytes - good.size(), ' ');  // JSON allows trailing whitespace
  ASSERT_EQ(good.size(), fgc::kMaxMessageBytes);
  EXPECT_TRUE(parse(good).trigger);
}

namespace {
std::string good_trigger() {
  return trigger_text({{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}});
}
std::string replaced(std::string s, const std::string& what, const std::string& with) {
  const auto at = s.find(what);
  if (at == std::string::npos)
    ADD_FAILURE() << what << " not in " << s;
  else
    s.replace(at, what.size(), with);
  return s;
}
}  // namespace

TEST(Inbound, DeepNestingIsRefusedWhileParsing) {
  // 20,000 levels would overflow the stack when a built value is destroyed: refused at level 33
  const std::string deep = std::string(20000, '[') + std::string(20000, ']');
  EXPECT_EQ(code(deep), "input.too_deep");
  const std::string deep_obj = replaced(good_trigger(), "\"pitch_deg\":0.0",
                                        "\"pitch_deg\":0.0,\"x\":" + std::string(40, '[') + std::string(40, ']'));
  EXPECT_EQ(code(deep_obj), "input.too_deep");
  // a modest depth that the schema allows is fine
  const std::string ok = replaced(good_trigger(), "\"pitch_deg\":0.0", "\"pitch_deg\":0.0,\"x\":[[[[1]]]]");
  EXPECT_TRUE(parse(ok).trigger);
}

TEST(Inbound, DuplicateKeysAreRefused) {
  EXPECT_EQ(code(replaced(good_trigger(), "\"capture_id\":\"c\"", "\"capture_id\":\"c\",\"capture_id\":\"d\"")),
            "input.duplicate_key");
  EXPECT_EQ(
      code(replaced(good_trigger(), "\"specversion\":\"1.0\"", "\"specversion\":\"1.0\",\"specversion\":\"1.0\"")),
      "input.duplicate_key");
}

TEST(Inbound, TimestampsThatAreNoRealInstant) {
  const std::string g = good_trigger();
  const std::string t = fgc::EnvelopeFactory("x").make(fgc::event::kError, {})["time"];  // now, well formed
  auto with_time = [&](const std::string& when) {
    auto j = nlohmann::json::parse(g);
    j["time"] = when;
    return j.dump();
  };
  EXPECT_EQ(code(with_time("2026-13-01T00:00:00.000Z")), "input.invalid_time");
  EXPECT_EQ(code(with_time("0000-01-01T00:00:00.000Z")), "input.invalid_time");
  EXPECT_EQ(code(with_time("2026-02-30T00:00:00.000Z")), "input.invalid_time");
  EXPECT_EQ(code(with_time("2026-01-01T24:00:00.000Z")), "input.invalid_time");
  EXPECT_EQ(code(with_time("2026-01-01T00:00:60.000Z")), "input.invalid_time");
  EXPECT_EQ(code(with_time(t + "\n")), "input.invalid_envelope");  // the pattern itself refuses a newline
  std::int64_t ms = 0;
  EXPECT_TRUE(fgc::parse_time_ms("2024-02-29T23:59:59.999Z", ms));
  EXPECT_EQ(ms, 1709251199999);
  EXPECT_TRUE(fgc::parse_time_ms("9999-12-31T23:59:59.999Z", ms));
  EXPECT_EQ(ms, fgc::kMaxUnixMs);
  EXPECT_FALSE(fgc::parse_time_ms("2023-02-29T00:00:00.000Z", ms));
}

TEST(Inbound, IntegersBeyondWhatTheCodeHolds) {
  const std::string g = good_trigger();
  EXPECT_EQ(code(replaced(g, "\"unix_ms\":1", "\"unix_ms\":123456789012345678901234567890")),
            "input.number_out_of_range");
  EXPECT_EQ(code(replaced(g, "\"unix_ms\":1", "\"unix_ms\":18446744073709551615")), "input.number_out_of_range");
  EXPECT_EQ(code(replaced(g, "\"unix_ms\":1", "\"unix_ms\":253402300800000")), "input.number_out_of_range");
  EXPECT_EQ(code(replaced(g, "\"sequence\":1", "\"sequence\":99999999999999999999999")), "input.number_out_of_range");
  EXPECT_EQ(code(replaced(g, "\"yaw_deg\":0.0", "\"yaw_deg\":" + std::string(400, '9'))), "input.number_out_of_range");
  // a huge float is a valid JSON number that overflows a double: out of range, as in Python
  EXPECT_EQ(code(replaced(g, "\"yaw_deg\":0.0", "\"yaw_deg\":-1e400")), "input.number_out_of_range");
  EXPECT_TRUE(parse(replaced(g, "\"unix_ms\":1", "\"unix_ms\":253402300799999")).trigger);
}

TEST(Inbound, NotUtf8) {
  const std::string g = good_trigger();
  EXPECT_EQ(code(replaced(g, "\"capture_id\":\"c\"", "\"capture_id\":\"\xff\xfe\"")), "input.not_utf8");
  EXPECT_EQ(code(replaced(g, "\"capture_id\":\"c\"", "\"capture_id\":\"\xed\xa0\x80\"")),
            "input.not_utf8");  // a UTF-16 surrogate encoded as UTF-8
  EXPECT_EQ(code(replaced(g, "\"capture_id\":\"c\"", "\"capture_id\":\"\xc0\xaf\"")), "input.not_utf8");  // overlong
  EXPECT_EQ(code(replaced(g, "\"pitch_deg\":0.0", "\"pitch_deg\":0.0,\"x\":\"\xf0\x9f\x98")), "input.not_utf8");
  EXPECT_EQ(code(replaced(g, "\"pitch_deg\":0.0", "\"pitch_deg\":0.0,\"x\":\"\\ud800\"")),
            "input.not_utf8");  // a \u escape of a lone surrogate
  // well-formed UTF-8 and a paired surrogate escape are fine
  EXPECT_TRUE(parse(replaced(g, "\"pitch_deg\":0.0", "\"pitch_deg\":0.0,\"x\":\"\xc3\xa9\xf0\x9f\x98\x80\"")).trigger);
  EXPECT_TRUE(parse(replaced(g, "\"pitch_deg\":0.0", "\"pitch_deg\":0.0,\"x\":\"\\ud83d\\ude00\"")).trigger);
}

TEST(Inbound, UnknownTypesAndTypesForOtherTopics) {
  auto j = nlohmann::json::parse(good_trigger());
  j["type"] = "fgc.made.up.v1";
  j["dataschema"] = "urn:fgc:schema:fgc.made.up.v1";
  EXPECT_EQ(code(j.dump()), "input.unknown_type");
  EXPECT_EQ(code(trigger_text({{"label", "cam0"}, {"online", true}}, fgc::event::kCameraStatus)),
            "input.unexpected_type");
}

TEST(Inbound, RetainedAndStaleTriggersAreRefused) {
  EXPECT_EQ(code(good_trigger(), true), "input.retained");
  fgc::EnvelopeFactory old("fgc/rig1/scheduler", [] { return fgc::now_unix_ms() - 60000; });
  const std::string stale =
      old.make(fgc::event::kCameraTrigger, {{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}})
          .dump();
  EXPECT_EQ(code(stale), "input.expired");
  fgc::EnvelopeFactory future("fgc/rig1/scheduler", [] { return fgc::now_unix_ms() + 60000; });
  EXPECT_EQ(code(future
                     .make(fgc::event::kCameraTrigger,
                           {{"capture_id", "c"}, {"unix_ms", 1}, {"yaw_deg", 0.0}, {"pitch_deg", 0.0}})
                     .dump()),
            "input.expired");
}
