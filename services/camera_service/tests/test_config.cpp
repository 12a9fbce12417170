// Purpose: unit tests of config loading: the good asset, each bad asset's message, env overrides, sim.toml.
#include <gtest/gtest.h>

#include <filesystem>

#include "config.hpp"

using fgc::ConfigError;
using fgc::load_config;

namespace {
std::string asset(const std::string& name) { return std::string(FGC_TEST_ASSETS) + "/" + name; }

std::string error_of(const std::string& file, const fgc::Env& env = {}) {
  try {
    load_config(asset(file), env);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Config, GoodFileParsesEveryKey) {
  const auto cfg = load_config(asset("good.toml"), {});
  EXPECT_EQ(cfg.rig_name, "testrig");
  EXPECT_EQ(cfg.broker_host, "10.0.0.5");
  EXPECT_EQ(cfg.broker_port, 1884);
  EXPECT_EQ(cfg.keepalive_s, 15);
  EXPECT_EQ(cfg.log_level, "DEBUG");
  EXPECT_EQ(cfg.log_format, "json");
  EXPECT_EQ(cfg.spool_dir, (std::filesystem::current_path() / "run/spool-test").string());
  EXPECT_EQ(cfg.schema_dir, "/opt/fgc/schemas");
  ASSERT_EQ(cfg.cameras.size(), 2u);
  const auto& a = cfg.cameras[0];
  EXPECT_EQ(a.label, "left");
  EXPECT_EQ(a.device_id, "FGC-SIM-0");
  EXPECT_EQ(a.pixel_format, "Mono16");
  EXPECT_EQ(a.width, 2448);
  EXPECT_EQ(a.height, 2048);
  EXPECT_EQ(a.offset_x, 8);
  EXPECT_EQ(a.offset_y, 4);
  EXPECT_DOUBLE_EQ(a.exposure_us, 1500.0);  // an integer is accepted for a float key
  EXPECT_DOUBLE_EQ(a.gain_db, 2.5);
  EXPECT_EQ(a.packet_size, 8192);
  EXPECT_EQ(a.inter_packet_delay, 2000);
  EXPECT_EQ(a.frame_timeout_ms, 1500);
  const auto& b = cfg.cameras[1];  // defaults
  EXPECT_EQ(b.offset_x, 0);
  EXPECT_DOUBLE_EQ(b.exposure_us, 10000.0);
  EXPECT_EQ(b.packet_size, 1400);
  EXPECT_EQ(b.frame_timeout_ms, 3000);
}

TEST(Config, RepositorySimConfigLoads) {
  const auto cfg = load_config(std::string(FGC_SCHEMA_DIR) + "/../config/sim.toml", {});
  EXPECT_EQ(cfg.rig_name, "rig1");
  EXPECT_EQ(cfg.cameras.size(), 4u);
}

TEST(Config, RepositoryRealRigExampleLoads) {
  const std::string path = std::string(FGC_SCHEMA_DIR) + "/../config/rig.example.toml";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not in this checkout";
  const auto cfg = load_config(path, {});
  ASSERT_FALSE(cfg.cameras.empty());
  EXPECT_EQ(cfg.cameras[0].width, 2448);
}

TEST(Config, EnvironmentOverrides) {
  const fgc::Env env = {{"FGC_RIG__NAME", "rigX"},
                        {"FGC_BROKER__HOST", "broker"},
                        {"FGC_BROKER__PORT", "2883"},
                        {"FGC_CAMERA_SERVICE__SPOOL_DIR", "/spool"},
                        {"FGC_CAMERA_SERVICE__SCHEMA_DIR", "rel/schemas"}};
  const auto cfg = load_config(asset("good.toml"), env);
  EXPECT_EQ(cfg.rig_name, "rigX");
  EXPECT_EQ(cfg.broker_host, "broker");
  EXPECT_EQ(cfg.broker_port, 2883);
  EXPECT_EQ(cfg.spool_dir, "/spool");
  EXPECT_EQ(cfg.schema_dir, (std::filesystem::current_path() / "rel/schemas").string());
}

TEST(Config, BadEnvironmentValueNamesVariableAndValue) {
  const auto msg = error_of("good.toml", {{"FGC_BROKER__PORT", "12ab"}});
  EXPECT_NE(msg.find("FGC_BROKER__PORT"), std::string::npos) << msg;
  EXPECT_NE(msg.find("12ab"), std::string::npos) << msg;
}

struct BadCase {
  const char* file;
  const char* must_contain_1;
  const char* must_contain_2;
};

void PrintTo(const BadCase& c, std::ostream* os) { *os << c.file; }

class BadConfig : public ::testing::TestWithParam<BadCase> {};

TEST_P(BadConfig, IsRejectedWithKeyAndValue) {
  const auto& p = GetParam();
  const std::string msg = error_of(p.file);
  ASSERT_FALSE(msg.empty()) << p.file << " was accepted";
  EXPECT_NE(msg.find(p.must_contain_1), std::string::npos) << msg;
  EXPECT_NE(msg.find(p.must_contain_2), std::string::npos) << msg;
}

INSTANTIATE_TEST_SUITE_P(
    Assets, BadConfig,
    ::testing::Values(BadCase{"bad_unknown_camera_key.toml", "camera_service.cameras[0].exposure", "unknown key"},
                      BadCase{"bad_unknown_service_key.toml", "camera_service.spool_directory", "unknown key"},
                      BadCase{"bad_pixel_format.toml", "pixel_format", "Mono12"},
                      BadCase{"bad_label_cmd.toml", "label", "reserved"},
                      BadCase{"bad_label_chars.toml", "label", "cam/0"},
                      BadCase{"bad_duplicate_label.toml", "cameras[1].label", "duplicate"},
                      BadCase{"bad_width_type.toml", "width", "\"640\""},
                      BadCase{"bad_packet_size.toml", "packet_size", "65000"},
                      BadCase{"bad_five_cameras.toml", "camera_service.cameras", "1 to 4"},
                      BadCase{"bad_syntax.toml", "syntax", "TOML"},
                      BadCase{"bad_no_cameras.toml", "camera_service.cameras", "required"},
                      BadCase{"does_not_exist.toml", "cannot read", "does_not_exist"}),
    [](const ::testing::TestParamInfo<BadCase>& info) {
      std::string n = info.param.file;
      n = n.substr(0, n.find('.'));
      for (auto& ch : n)
        if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
      return n;
    });
