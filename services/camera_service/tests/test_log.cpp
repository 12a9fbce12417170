// Purpose: unit tests of the log line format: the same text and JSON shapes as fgc_common.logs.
#include <gtest/gtest.h>

#include <regex>

#include <nlohmann/json.hpp>

#include "log.hpp"

TEST(Log, TextLineHasPythonsShape) {
  const std::string line = fgc::log::format_line(fgc::log::Level::warning, "bus", "broker lost",
                                                 {{"capture_id", "c-1"}}, false, 1797130237584);
  const std::regex shape(
      R"(^\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2},584 WARNING fgc\.camera_service\.bus: broker lost capture_id=c-1$)");
  EXPECT_TRUE(std::regex_match(line, shape)) << line;
}

TEST(Log, JsonLineHasPythonsKeys) {
  const std::string line =
      fgc::log::format_line(fgc::log::Level::info, "camera", "online", {{"label", "cam0"}}, true, 1797130237584);
  const auto j = nlohmann::json::parse(line);
  EXPECT_EQ(j["time"], "2026-12-13T02:50:37.584Z");
  EXPECT_EQ(j["level"], "INFO");
  EXPECT_EQ(j["logger"], "fgc.camera_service.camera");
  EXPECT_EQ(j["msg"], "online");
  EXPECT_EQ(j["label"], "cam0");
  EXPECT_FALSE(j.contains("message"));
}
