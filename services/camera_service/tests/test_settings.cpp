// Purpose: unit tests of the settings order, read-back, unsupported features and rejected values.
#include <gtest/gtest.h>

#include <algorithm>

#include "fake_device.hpp"
#include "settings.hpp"

using fgc::test::FakeDevice;

namespace {
fgc::CameraConfig cam() {
  fgc::CameraConfig c;
  c.label = "cam0";
  c.device_id = "x";
  c.pixel_format = "Mono16";
  c.width = 320;
  c.height = 240;
  c.offset_x = 16;
  c.offset_y = 8;
  c.exposure_us = 2000;
  c.gain_db = 0;
  c.packet_size = 1400;
  c.inter_packet_delay = 100;
  return c;
}
std::size_t pos(const std::vector<std::string>& log, const std::string& entry) {
  const auto it = std::find(log.begin(), log.end(), entry);
  return it == log.end() ? std::string::npos : static_cast<std::size_t>(it - log.begin());
}
}  // namespace

TEST(Settings, AppliedInTheDocumentedOrder) {
  FakeDevice d;
  d.ints["GevSCPD"] = 0;
  const auto applied = fgc::apply_settings(d, cam(), "cam0");
  const auto& L = d.log;
  const std::vector<std::string> expected = {"AcquisitionStop()",
                                             "TriggerMode=Off",
                                             "PixelFormat=Mono16",
                                             "Width=320",
                                             "Height=240",
                                             "OffsetX=16",
                                             "OffsetY=8",
                                             "ExposureTimeAbs=2000",
                                             "no-packet-size-negotiation",
                                             "GevSCPSPacketSize=1400",
                                             "GevSCPD=100",
                                             "TriggerSelector=FrameStart",
                                             "TriggerMode=On",
                                             "TriggerSource=Software",
                                             "AcquisitionMode=Continuous"};
  std::size_t last = 0;
  for (const auto& e : expected) {
    // search after the previous hit: TriggerMode/TriggerSelector appear twice
    const auto it = std::find(L.begin() + static_cast<long>(last), L.end(), e);
    ASSERT_NE(it, L.end()) << "missing or out of order: " << e;
    last = static_cast<std::size_t>(it - L.begin()) + 1;
  }
  EXPECT_LT(pos(L, "TriggerMode=Off"), pos(L, "PixelFormat=Mono16"));
  EXPECT_EQ(applied.values["pixel_format"], "Mono16");
  EXPECT_EQ(applied.values["width"], 320);
  EXPECT_EQ(applied.values["offset_x"], 16);
  EXPECT_EQ(applied.values["packet_size"], 1400);
  EXPECT_EQ(applied.values["inter_packet_delay"], 100);
  EXPECT_EQ(applied.values["trigger_mode"], "On");
  EXPECT_EQ(applied.values["exposure_feature"], "ExposureTimeAbs");
  ASSERT_TRUE(applied.exposure_us.has_value());
  EXPECT_DOUBLE_EQ(*applied.exposure_us, 2000.0);
  EXPECT_EQ(fgc::settings_order().front(), "acquisition_stop");
  EXPECT_EQ(fgc::settings_order().back(), "acquisition_mode");
}

TEST(Settings, AbsentFeaturesAreReportedNotSilent) {
  FakeDevice d;  // no Gain (only GainRaw), no GevSCPD
  const auto applied = fgc::apply_settings(d, cam(), "cam0");
  const auto j = applied.to_json();
  ASSERT_EQ(j["unsupported"].size(), 2u) << j.dump();
  EXPECT_NE(j["unsupported"][0].get<std::string>().find("gain_db"), std::string::npos);
  EXPECT_NE(j["unsupported"][1].get<std::string>().find("GevSCPD"), std::string::npos);
  EXPECT_FALSE(applied.gain_db.has_value());
  EXPECT_EQ(pos(d.log, "GainRaw=0"), std::string::npos);  // never written from a dB value
}

TEST(Settings, SfncNamesArePreferred) {
  FakeDevice d;
  d.floats["ExposureTime"] = 1.0;
  d.floats["Gain"] = 0.0;
  d.ints["GevSCPD"] = 0;
  const auto applied = fgc::apply_settings(d, cam(), "cam0");
  EXPECT_EQ(applied.values["exposure_feature"], "ExposureTime");
  ASSERT_TRUE(applied.gain_db.has_value());
  EXPECT_TRUE(applied.unsupported.empty());
}

TEST(Settings, RejectedValueNamesFeatureAndValue) {
  FakeDevice d;
  d.reject.insert("PixelFormat=Mono16");
  try {
    fgc::apply_settings(d, cam(), "cam0");
    FAIL();
  } catch (const fgc::SettingError& e) {
    EXPECT_NE(std::string(e.what()).find("PixelFormat=Mono16"), std::string::npos) << e.what();
  } catch (const fgc::DeviceError& e) {
    EXPECT_NE(std::string(e.what()).find("PixelFormat=Mono16"), std::string::npos) << e.what();
  }
}

TEST(Settings, GeometryRoundedByTheCameraIsAnError) {
  FakeDevice d;
  d.round_to["Width"] = 16;
  auto c = cam();
  c.width = 330;
  try {
    fgc::apply_settings(d, c, "cam0");
    FAIL();
  } catch (const fgc::SettingError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("Width=330"), std::string::npos) << m;
    EXPECT_NE(m.find("320"), std::string::npos) << m;
  }
}

TEST(Settings, MissingMandatoryFeatureIsAnError) {
  FakeDevice d;
  d.strings.erase("TriggerSource");
  EXPECT_THROW(fgc::apply_settings(d, cam(), "cam0"), fgc::SettingError);
}
