// Purpose: unit tests of incoming-message validation: size, JSON (NaN/Infinity), envelope, type, data.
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
fgc::InboundResult parse(const std::string& s) { return fgc::parse_trigger_message(s.data(), s.size(), schemas()); }
std::string code(const std::string& s) {
  const auto r = parse(s);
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
  EXPECT_EQ(code(huge), "input.malformed_json");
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
