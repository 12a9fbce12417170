// Purpose: contract tests: every event this service publishes validates against the real schema files
// (valijson), envelope fields are exact, and the validator really rejects invalid documents.
#include <gtest/gtest.h>

#include <regex>

#include "events.hpp"
#include "schema_registry.hpp"

namespace {
const fgc::SchemaRegistry& schemas() {
  static fgc::SchemaRegistry r(FGC_SCHEMA_DIR);
  return r;
}

fgc::ojson frame_data() {
  return {{"capture_id", "c-1"},
          {"label", "cam0"},
          {"width", 640},
          {"height", 480},
          {"pixel_format", "Mono8"},
          {"unix_ms", 1797130237584},
          {"yaw_deg", -30.0},
          {"pitch_deg", 20.0},
          {"frame_id", 65401},
          {"device_timestamp_ns", 1797130237584279000ull},
          {"system_timestamp_ns", 1797130237588437000ull},
          {"exposure_us", 2000.0},
          {"payload_bytes", 307200},
          {"serial", "FGC-SIM-0"},
          {"spool_path", "/work/main/run/spool/c-1.cam0.frame"}};
}
}  // namespace

TEST(Envelope, FieldsAreExact) {
  fgc::EnvelopeFactory f("fgc/rig1/camera_service", [] { return std::int64_t{1797130237584}; });
  const auto e1 = f.make(fgc::event::kCameraFrame, frame_data());
  const auto e2 = f.make(fgc::event::kCameraFrame, frame_data());
  EXPECT_EQ(e1["specversion"], "1.0");
  EXPECT_EQ(e1["source"], "fgc/rig1/camera_service");
  EXPECT_EQ(e1["type"], "fgc.camera.frame.v1");
  EXPECT_EQ(e1["datacontenttype"], "application/json");
  EXPECT_EQ(e1["dataschema"], "urn:fgc:schema:fgc.camera.frame.v1");
  EXPECT_EQ(e1["time"], "2026-12-13T02:50:37.584Z");
  EXPECT_EQ(e1["sequence"], 1);
  EXPECT_EQ(e2["sequence"], 2);
  EXPECT_NE(e1["id"], e2["id"]);
  const std::regex uuid7("^[0-9a-f]{8}-[0-9a-f]{4}-7[0-9a-f]{3}-[89ab][0-9a-f]{3}-[0-9a-f]{12}$");
  EXPECT_TRUE(std::regex_match(e1["id"].get<std::string>(), uuid7)) << e1["id"];
  // the UUIDv7 timestamp is the event time (48 bits of unix ms: 0x01a2 ... for 2026)
  char hex[16];
  std::snprintf(hex, sizeof hex, "%012llx", 1797130237584ull);
  const std::string id = e1["id"].get<std::string>();
  EXPECT_EQ(id.substr(0, 8) + id.substr(9, 4), std::string(hex));
  const auto will = f.make_last_will(fgc::event::kServiceStatus,
                                     {{"service", "camera_service"}, {"state", "offline"}, {"version", "0.1.0"}});
  EXPECT_EQ(will["sequence"], 0);
  EXPECT_EQ(f.make(fgc::event::kError, fgc::error_data(fgc::error_code::kHandlerException, "m"))["sequence"], 3);
}

TEST(Envelope, TimeIsUtcWithMilliseconds) {
  EXPECT_EQ(fgc::format_time_ms(0), "1970-01-01T00:00:00.000Z");
  EXPECT_EQ(fgc::format_time_ms(1797130237005), "2026-12-13T02:50:37.005Z");
}

TEST(Contract, EveryPublishedTypeValidates) {
  fgc::EnvelopeFactory f("fgc/rig1/camera_service");
  fgc::ojson status = {{"label", "cam0"},
                       {"online", true},
                       {"device_id", "127.0.0.1"},
                       {"model", "Fake"},
                       {"vendor", "Aravis"},
                       {"serial", "FGC-SIM-0"},
                       {"address", "127.0.0.1"},
                       {"settings", {{"pixel_format", "Mono8"}, {"unsupported", {"gain_db (no Gain feature)"}}}},
                       {"stats",
                        {{"frames", 3},
                         {"incomplete", 0},
                         {"timeouts", 1},
                         {"resent_packets", 0},
                         {"missing_packets", 0},
                         {"reconnects", 0}}}};
  fgc::ojson offline = {{"label", "cam1"}, {"online", false}, {"reason", "cannot open camera"}};
  fgc::ojson service = {{"service", "camera_service"},
                        {"state", "online"},
                        {"version", "0.1.0"},
                        {"config_digest", "sha256:00"},
                        {"pid", 42},
                        {"host", "vm"},
                        {"started_at", "2026-12-13T02:45:40.123Z"}};
  const std::vector<std::pair<const fgc::registry::EventKind*, fgc::ojson>> cases = {
      {&fgc::event::kCameraFrame, frame_data()},
      {&fgc::event::kCameraStatus, status},
      {&fgc::event::kCameraStatus, offline},
      {&fgc::event::kServiceStatus, service},
      {&fgc::event::kError,
       fgc::error_data(fgc::error_code::kCameraTimeout, "cam0: no frame within 3000 ms", "", "", -1, "c-1")},
      {&fgc::event::kError, fgc::error_data(fgc::error_code::kInputMalformedJson, "parse error",
                                            "fgc/rig1/camera/cmd/trigger", std::string(5000, 'x'), 5000)},
  };
  for (const auto& [kind, data] : cases) {
    const std::string text = f.make(*kind, data).dump();
    EXPECT_EQ(schemas().validate_message(text), "") << kind->type << " " << text;
  }
  const std::string will = f.make_last_will(fgc::event::kServiceStatus, service).dump();
  EXPECT_EQ(schemas().validate_message(will), "");
}

TEST(Contract, ValidatorRejectsInvalidDocuments) {
  fgc::EnvelopeFactory f("fgc/rig1/camera_service");
  auto bad_frame = frame_data();
  bad_frame["pixel_format"] = "Mono12";
  EXPECT_NE(schemas().validate_message(f.make(fgc::event::kCameraFrame, bad_frame).dump()), "");
  auto missing = frame_data();
  missing.erase("spool_path");
  EXPECT_NE(schemas().validate_message(f.make(fgc::event::kCameraFrame, missing).dump()), "");
  auto env = f.make(fgc::event::kCameraFrame, frame_data());
  env["time"] = "2026-12-13T02:45:40Z";
  EXPECT_NE(schemas().validate_message(env.dump()), "");
  EXPECT_NE(schemas().validate_data(fgc::event::kError.type,
                                    {{"service", "Camera Service"}, {"code", "x"}, {"message", "m"}}),
            "");
}

TEST(Contract, ErrorInputIsTruncatedToValidUtf8) {
  const std::string junk = std::string("\xff\xfe", 2) + std::string(3000, 'a');
  const auto d =
      fgc::error_data(fgc::error_code::kInputMalformedJson, "m", "t", junk, static_cast<std::int64_t>(junk.size()));
  const std::string in = d["input"].get<std::string>();
  EXPECT_EQ(d["input_bytes"], 3002);
  fgc::EnvelopeFactory f("fgc/rig1/camera_service");
  EXPECT_EQ(schemas().validate_message(f.make(fgc::event::kError, d).dump()), "");
  EXPECT_EQ(fgc::truncate_utf8("h\xc3\xa9llo", 2), "h\xc3\xa9");
}

TEST(Topics, ComeFromTheRegistryTemplates) {
  EXPECT_EQ(fgc::topic_of(fgc::event::kCameraFrame, "rig1", {"cam0", ""}), "fgc/rig1/camera/cam0/frame");
  EXPECT_EQ(fgc::topic_of(fgc::event::kCameraStatus, "rig1", {"cam0", ""}), "fgc/rig1/camera/cam0/status");
  EXPECT_EQ(fgc::topic_of(fgc::event::kServiceStatus, "r2", {"", "camera_service"}), "fgc/r2/camera_service/status");
  EXPECT_EQ(fgc::topic_of(fgc::event::kCameraTrigger, "rig1"), "fgc/rig1/camera/cmd/trigger");
  EXPECT_EQ(fgc::topic_of(fgc::event::kError, "rig1"), "fgc/rig1/error");
  EXPECT_EQ(fgc::source_of("rig1"), "fgc/rig1/camera_service");
  EXPECT_THROW(fgc::topic_of(fgc::event::kCameraFrame, "rig1"), std::logic_error);  // {label} missing
  // QoS and retain are the registry's: statuses retained, frames and errors not
  EXPECT_TRUE(fgc::event::kCameraStatus.retain);
  EXPECT_TRUE(fgc::event::kServiceStatus.retain);
  EXPECT_FALSE(fgc::event::kCameraFrame.retain);
  EXPECT_EQ(fgc::event::kCameraFrame.qos, 1);
}

TEST(Contract, EveryRegisteredErrorCodeIsInTheErrorSchema) {
  fgc::EnvelopeFactory f("fgc/rig1/camera_service");
  for (const char* code : fgc::registry::kAllErrorCodes) {
    EXPECT_TRUE(fgc::is_registered_error_code(code));
    EXPECT_EQ(schemas().validate_message(f.make(fgc::event::kError, fgc::error_data(code, "m")).dump()), "") << code;
  }
  EXPECT_FALSE(fgc::is_registered_error_code("camera.made_up"));
}
