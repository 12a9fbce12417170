// Purpose: unit tests of the capture-id rule.
#include <gtest/gtest.h>

#include "labels.hpp"

TEST(Labels, CaptureIds) {
  EXPECT_TRUE(fgc::is_valid_capture_id("c-000123_a"));
  EXPECT_TRUE(fgc::is_valid_capture_id(std::string(64, 'x')));
  EXPECT_FALSE(fgc::is_valid_capture_id(std::string(65, 'x')));
  EXPECT_FALSE(fgc::is_valid_capture_id("../etc"));
  EXPECT_FALSE(fgc::is_valid_capture_id("a.b"));
  EXPECT_FALSE(fgc::is_valid_capture_id(""));
}
