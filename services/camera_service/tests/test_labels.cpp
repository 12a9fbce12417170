// Purpose: unit tests of the label and capture-id rules.
#include <gtest/gtest.h>

#include "labels.hpp"

TEST(Labels, AcceptsTheAllowedAlphabet) {
  EXPECT_TRUE(fgc::is_valid_label("cam0"));
  EXPECT_TRUE(fgc::is_valid_label("Left_cam-2"));
  EXPECT_TRUE(fgc::is_valid_label(std::string(32, 'a')));
  EXPECT_TRUE(fgc::is_valid_label("cmd0"));
  EXPECT_TRUE(fgc::is_valid_label("CMD"));  // only the exact reserved word collides with the topic
}

TEST(Labels, RejectsBadLabels) {
  std::string why;
  EXPECT_FALSE(fgc::is_valid_label("", &why));
  EXPECT_FALSE(fgc::is_valid_label(std::string(33, 'a')));
  for (const char* s : {"cam 0", "cam/0", "cam.0", "cam+", "cam#", "kamera\xc3\xa9"})
    EXPECT_FALSE(fgc::is_valid_label(s)) << s;
  EXPECT_FALSE(fgc::is_valid_label("cmd", &why));
  EXPECT_NE(why.find("reserved"), std::string::npos);
}

TEST(Labels, CaptureIds) {
  EXPECT_TRUE(fgc::is_valid_capture_id("c-000123_a"));
  EXPECT_TRUE(fgc::is_valid_capture_id(std::string(64, 'x')));
  EXPECT_FALSE(fgc::is_valid_capture_id(std::string(65, 'x')));
  EXPECT_FALSE(fgc::is_valid_capture_id("../etc"));
  EXPECT_FALSE(fgc::is_valid_capture_id("a.b"));
  EXPECT_FALSE(fgc::is_valid_capture_id(""));
}
