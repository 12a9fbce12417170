// Purpose: unit tests of the spool writer: byte layout, round trip, no temp left, no overwrite.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "generated/registry.hpp"
#include "spool.hpp"

namespace fs = std::filesystem;

namespace {
class SpoolTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fgc-spool-test-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  nlohmann::ordered_json header(std::size_t bytes) {
    return {{"capture_id", "c1"},
            {"label", "cam0"},
            {"width", 4},
            {"height", 2},
            {"pixel_format", "Mono16"},
            {"unix_ms", 1700000000000},
            {"yaw_deg", 1.5},
            {"pitch_deg", -2.0},
            {"frame_id", 7},
            {"device_timestamp_ns", 1},
            {"system_timestamp_ns", 2},
            {"exposure_us", 2000.0},
            {"payload_bytes", bytes},
            {"serial", "S1"},
            {"orientation", "as_delivered"}};
  }
  fs::path dir_;
};
}  // namespace

TEST_F(SpoolTest, RoundTripAndLayout) {
  fgc::ensure_spool_dir(dir_.string());  // creates the missing directory
  std::string px;
  for (int i = 0; i < 16; ++i) px.push_back(static_cast<char>(i * 7));
  const auto path = fgc::write_spool_file(dir_.string(), "c1", "cam0", header(16), px.data(), px.size());
  EXPECT_EQ(path, (dir_ / "c1.cam0.frame").string());
  EXPECT_FALSE(fs::exists(dir_ / ".c1.cam0.frame.tmp"));

  std::ifstream in(path, std::ios::binary);
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_GE(all.size(), 12u);
  EXPECT_EQ(all.substr(0, 8), "FGCSPL02");
  const auto* b = reinterpret_cast<const unsigned char*>(all.data());
  const std::uint32_t n = b[8] | (b[9] << 8) | (b[10] << 16) | (b[11] << 24);
  EXPECT_EQ(all.size(), 12 + n + 16);
  const auto h = nlohmann::json::parse(all.substr(12, n));
  EXPECT_EQ(h["pixel_format"], "Mono16");
  EXPECT_FALSE(h.contains("spool_path"));
  EXPECT_EQ(all.substr(12 + n), px);

  const auto f = fgc::read_spool_file(path);
  EXPECT_EQ(f.header["capture_id"], "c1");
  EXPECT_EQ(f.header["payload_bytes"], 16);
  EXPECT_EQ(f.pixels, px);
}

TEST_F(SpoolTest, FillWritesThePixelsAndAHeaderNeedsItsOrientation) {
  fgc::ensure_spool_dir(dir_.string());
  auto h = header(16);
  h["orientation"] = "rot90ccw";
  const auto path = fgc::write_spool_file(dir_.string(), "c1", "cam0", h, 16, [](unsigned char* dst) {
    for (int i = 0; i < 16; ++i) dst[i] = static_cast<unsigned char>(100 + i);
  });
  const auto f = fgc::read_spool_file(path);
  EXPECT_EQ(f.header["orientation"], "rot90ccw");
  ASSERT_EQ(f.pixels.size(), 16u);
  for (int i = 0; i < 16; ++i) EXPECT_EQ(static_cast<unsigned char>(f.pixels[i]), 100 + i);
  for (const nlohmann::ordered_json& bad : {nlohmann::ordered_json("sideways"), nlohmann::ordered_json(1)}) {
    auto hb = header(16);
    hb["capture_id"] = "c2";
    hb["orientation"] = bad;
    EXPECT_THROW(fgc::write_spool_file(dir_.string(), "c2", "cam0", hb, std::string(16, 'x').data(), 16),
                 fgc::SpoolError);
  }
  auto none = header(16);
  none.erase("orientation");
  EXPECT_THROW(fgc::write_spool_file(dir_.string(), "c2", "cam0", none, std::string(16, 'x').data(), 16),
               fgc::SpoolError);
  EXPECT_FALSE(fs::exists(dir_ / "c2.cam0.frame"));
}

TEST_F(SpoolTest, ReaderAcceptsAVersion1File) {
  fgc::ensure_spool_dir(dir_.string());
  const std::string text = R"({"capture_id":"c1","payload_bytes":2})";
  std::string all = "FGCSPL01";
  for (int k = 0; k < 4; ++k) all.push_back(static_cast<char>((text.size() >> (8 * k)) & 0xff));
  all += text + "ab";
  { std::ofstream(dir_ / "c1.cam0.frame", std::ios::binary) << all; }
  EXPECT_EQ(fgc::read_spool_file((dir_ / "c1.cam0.frame").string()).pixels, "ab");
  { std::ofstream(dir_ / "c1.cam0.frame", std::ios::binary) << "FGCSPL09" + all.substr(8); }
  EXPECT_THROW(fgc::read_spool_file((dir_ / "c1.cam0.frame").string()), fgc::SpoolError);
}

TEST_F(SpoolTest, NeverReplacesAnExistingFrame) {
  fgc::ensure_spool_dir(dir_.string());
  const std::string a(16, 'a'), b(16, 'b');
  fgc::write_spool_file(dir_.string(), "c1", "cam0", header(16), a.data(), a.size());
  try {
    fgc::write_spool_file(dir_.string(), "c1", "cam0", header(16), b.data(), b.size());
    FAIL() << "second write accepted";
  } catch (const fgc::SpoolError& e) {
    EXPECT_STREQ(e.code(), fgc::registry::error_code::kSpoolExists);
  }
  EXPECT_EQ(fgc::read_spool_file((dir_ / "c1.cam0.frame").string()).pixels, a);
  EXPECT_FALSE(fs::exists(dir_ / ".c1.cam0.frame.tmp"));
}

TEST_F(SpoolTest, RejectsHeaderSizeMismatch) {
  fgc::ensure_spool_dir(dir_.string());
  const std::string a(10, 'a');
  EXPECT_THROW(fgc::write_spool_file(dir_.string(), "c1", "cam0", header(16), a.data(), a.size()), fgc::SpoolError);
  EXPECT_FALSE(fs::exists(dir_ / "c1.cam0.frame"));
}

TEST_F(SpoolTest, ReaderRejectsTruncatedFile) {
  fgc::ensure_spool_dir(dir_.string());
  const std::string a(16, 'a');
  const auto path = fgc::write_spool_file(dir_.string(), "c1", "cam0", header(16), a.data(), a.size());
  fs::resize_file(path, fs::file_size(path) - 1);
  EXPECT_THROW(fgc::read_spool_file(path), fgc::SpoolError);
}

TEST_F(SpoolTest, PrepareRefusesAWritableDirAndRemovesLeftovers) {
  fs::create_directories(dir_);
  fs::permissions(dir_, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec);
  { std::ofstream(dir_ / ".c9.cam0.frame.tmp") << "half"; }
  { std::ofstream(dir_ / "c8.cam0.frame") << "whole"; }
  { std::ofstream(dir_ / ".capture-ids") << "c8\n"; }
  EXPECT_EQ(fgc::prepare_spool_dir(dir_.string()), 1);
  EXPECT_FALSE(fs::exists(dir_ / ".c9.cam0.frame.tmp"));
  EXPECT_TRUE(fs::exists(dir_ / "c8.cam0.frame"));  // only temporary files go
  EXPECT_TRUE(fs::exists(dir_ / ".capture-ids"));
  fs::permissions(dir_, fs::perms::group_write, fs::perm_options::add);
  try {
    fgc::prepare_spool_dir(dir_.string());
    ADD_FAILURE() << "a group-writable spool dir was accepted";
  } catch (const fgc::SpoolError& e) {
    EXPECT_STREQ(e.code(), fgc::registry::error_code::kSpoolDirFailed);
    EXPECT_NE(std::string(e.what()).find("0770"), std::string::npos) << e.what();
  }
}

TEST_F(SpoolTest, QuotaRefusesWhatDoesNotFitAndClearsWhenSpaceReturns) {
  fgc::ensure_spool_dir(dir_.string());
  fgc::SpoolQuota q(dir_.string(), 1000);
  { std::ofstream(dir_ / "a.cam0.frame") << std::string(600, 'x'); }
  EXPECT_TRUE(q.reserve(300));   // 600 + 300 <= 1000
  EXPECT_FALSE(q.reserve(200));  // 600 + 300 reserved + 200 > 1000
  EXPECT_TRUE(q.full());
  q.release(300);
  EXPECT_TRUE(q.recheck());  // the refused 200 fits now: full clears, reported as a change
  EXPECT_FALSE(q.full());
  EXPECT_FALSE(q.reserve(500));
  EXPECT_FALSE(q.recheck());  // still 600 used: the refused 500 does not fit
  EXPECT_TRUE(q.full());
  fs::remove(dir_ / "a.cam0.frame");  // the encoder took the frame
  EXPECT_TRUE(q.recheck());
  EXPECT_FALSE(q.full());
}
