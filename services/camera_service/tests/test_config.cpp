// Purpose: unit tests of config loading: the good asset, each bad asset's message, env overrides, sim.toml.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>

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
  EXPECT_EQ(cfg.rig.name, "testrig");
  EXPECT_EQ(cfg.broker.host, "10.0.0.5");
  EXPECT_EQ(cfg.broker.port, 1884);
  EXPECT_EQ(cfg.broker.keepalive_s, 15);
  EXPECT_EQ(cfg.logging.level, "DEBUG");
  EXPECT_EQ(cfg.logging.format, "json");
  EXPECT_EQ(cfg.camera_service.spool_dir, (std::filesystem::current_path() / "run/spool-test").string());
  EXPECT_EQ(cfg.camera_service.schema_dir, "/opt/fgc/schemas");
  EXPECT_EQ(cfg.camera_service.stream_buffers, 2);
  EXPECT_TRUE(cfg.camera_service.packet_socket);
  ASSERT_EQ(cfg.camera_service.cameras.size(), 2u);
  const auto& a = cfg.camera_service.cameras[0];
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
  const auto& b = cfg.camera_service.cameras[1];  // defaults
  EXPECT_EQ(b.offset_x, 0);
  EXPECT_DOUBLE_EQ(b.exposure_us, 10000.0);
  EXPECT_EQ(b.packet_size, 1400);
  EXPECT_EQ(b.frame_timeout_ms, 3000);
}

TEST(Config, RepositorySimConfigLoads) {
  const auto cfg = load_config(std::string(FGC_SCHEMA_DIR) + "/../config/sim.toml", {});
  EXPECT_EQ(cfg.rig.name, "rig1");
  EXPECT_EQ(cfg.camera_service.cameras.size(), 4u);
}

TEST(Config, RepositoryRealRigExampleLoads) {
  const std::string path = std::string(FGC_SCHEMA_DIR) + "/../config/rig.example.toml";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not in this checkout";
  const auto cfg = load_config(path, {});
  ASSERT_FALSE(cfg.camera_service.cameras.empty());
  EXPECT_EQ(cfg.camera_service.cameras[0].width, 2448);
}

TEST(Config, EnvironmentOverrides) {
  const fgc::Env env = {{"FGC_RIG__NAME", "rigX"},
                        {"FGC_BROKER__HOST", "broker"},
                        {"FGC_BROKER__PORT", "2883"},
                        {"FGC_CAMERA_SERVICE__SPOOL_DIR", "/spool"},
                        {"FGC_CAMERA_SERVICE__SCHEMA_DIR", "rel/schemas"}};
  const auto cfg = load_config(asset("good.toml"), env);
  EXPECT_EQ(cfg.rig.name, "rigX");
  EXPECT_EQ(cfg.broker.host, "broker");
  EXPECT_EQ(cfg.broker.port, 2883);
  EXPECT_EQ(cfg.camera_service.spool_dir, "/spool");
  EXPECT_EQ(cfg.camera_service.schema_dir, (std::filesystem::current_path() / "rel/schemas").string());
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
    ::testing::Values(BadCase{"bad_unknown_camera_key.toml", "[camera_service] cameras[0].exposure", "unknown key"},
                      BadCase{"bad_unknown_service_key.toml", "[camera_service] spool_directory", "unknown key"},
                      BadCase{"bad_pixel_format.toml", "pixel_format", "Mono12"},
                      BadCase{"bad_label_cmd.toml", "label", "reserved"},
                      BadCase{"bad_label_chars.toml", "label", "cam/0"},
                      BadCase{"bad_duplicate_label.toml", "cameras[1].label", "duplicate"},
                      BadCase{"bad_width_type.toml", "width", "\"640\""},
                      BadCase{"bad_packet_size.toml", "packet_size", "65000"},
                      BadCase{"bad_stream_buffers.toml", "[camera_service] stream_buffers = 0", "[1, 64]"},
                      BadCase{"bad_packet_socket.toml", "[camera_service] packet_socket = \"no\"", "true or false"},
                      BadCase{"bad_five_cameras.toml", "[camera_service] cameras = [5 entries]", "1 to 4"},
                      BadCase{"bad_syntax.toml", "syntax", "TOML"},
                      BadCase{"bad_no_cameras.toml", "[camera_service] cameras", "required"},
                      BadCase{"does_not_exist.toml", "cannot read", "does_not_exist"}),
    [](const ::testing::TestParamInfo<BadCase>& info) {
      std::string n = info.param.file;
      n = n.substr(0, n.find('.'));
      for (auto& ch : n)
        if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
      return n;
    });

namespace {
std::string minimal(const std::string& broker_lines) {
  return "[broker]\n" + broker_lines +
         "\n[camera_service]\n[[camera_service.cameras]]\nlabel = \"c\"\ndevice_id = \"127.0.0.9\"\n"
         "pixel_format = \"Mono8\"\nwidth = 8\nheight = 8\n";
}
struct TempDir {
  TempDir() : path(std::filesystem::temp_directory_path() / ("fgc-cfg-" + std::to_string(::getpid()))) {
    std::filesystem::create_directories(path);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  std::filesystem::path path;
};
void write_file(const std::filesystem::path& p, const std::string& text) { std::ofstream(p) << text; }
}  // namespace

TEST(Config, BrokerUserDefaultsToTheServiceNameWithoutPassword) {
  TempDir d;
  const auto cfg = fgc::load_config_text(minimal("credentials_dir = \"" + (d.path / "none").string() + "\""), {});
  EXPECT_EQ(cfg.broker.username, "camera_service");
  EXPECT_EQ(cfg.broker.password, "");
  EXPECT_EQ(cfg.broker.tls_ca, "");
}

TEST(Config, PasswordFromCredentialsDirByUserName) {
  TempDir d;
  write_file(d.path / "camera_service.password", "from-dir\n");
  const auto cfg = fgc::load_config_text(minimal("credentials_dir = \"" + d.path.string() + "\""), {});
  EXPECT_EQ(cfg.broker.password, "from-dir");
  EXPECT_EQ(cfg.broker_password_source, (d.path / "camera_service.password").string());
}

TEST(Config, PasswordFileWinsOverCredentialsDirAndPasswordWinsOverBoth) {
  TempDir d;
  write_file(d.path / "camera_service.password", "from-dir");
  write_file(d.path / "other", "from-file\r\n");
  const std::string lines = "credentials_dir = \"" + d.path.string() + "\"\npassword_file = \"" +
                            (d.path / "other").string() + "\"\nusername = \"\"";
  EXPECT_EQ(fgc::load_config_text(minimal(lines), {}).broker.password, "from-file");
  EXPECT_EQ(fgc::load_config_text(minimal(lines), {{"FGC_BROKER__PASSWORD", "inline"}}).broker.password, "inline");
  const auto env = fgc::load_config_text(minimal(lines), {{"FGC_BROKER__USERNAME", "cam-b"}});
  EXPECT_EQ(env.broker.username, "cam-b");
}

TEST(Config, MissingPasswordFileOrTlsFileNamesTheKey) {
  std::string msg;
  try {
    fgc::load_config_text(minimal("password_file = \"/nonexistent/pw\""), {});
  } catch (const fgc::ConfigError& e) {
    msg = e.what();
  }
  EXPECT_NE(msg.find("broker.password_file"), std::string::npos) << msg;
  msg.clear();
  try {
    fgc::load_config_text(minimal(""), {{"FGC_BROKER__TLS_CA", "/nonexistent/ca.crt"}});
  } catch (const fgc::ConfigError& e) {
    msg = e.what();
  }
  EXPECT_NE(msg.find("broker.tls_ca"), std::string::npos) << msg;
}

TEST(Config, ClientCertificateNeedsItsKeyAndTls) {
  TempDir d;
  write_file(d.path / "c.crt", "x");
  EXPECT_THROW(fgc::load_config_text(minimal("tls_cert = \"" + (d.path / "c.crt").string() + "\""), {}),
               fgc::ConfigError);
  const std::string ok = "tls_ca = \"" + (d.path / "c.crt").string() + "\"\ntls_cert = \"" +
                         (d.path / "c.crt").string() + "\"\ntls_key = \"" + (d.path / "c.crt").string() + "\"";
  EXPECT_EQ(fgc::load_config_text(minimal(ok), {}).broker.tls_key, (d.path / "c.crt").string());
}

namespace {
std::string service_error(const std::string& service_lines, const fgc::Env& env = {}) {
  std::string text = minimal("");
  text.replace(text.find("[camera_service]\n"), 17, "[camera_service]\n" + service_lines + "\n");
  try {
    fgc::load_config_text(text, env);
  } catch (const fgc::ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Config, StreamBuffersAndPacketSocketDefaultToFourBuffersOnAUdpSocket) {
  const auto cfg = fgc::load_config_text(minimal(""), {});
  EXPECT_EQ(cfg.camera_service.stream_buffers, 4);
  EXPECT_FALSE(cfg.camera_service.packet_socket);
  EXPECT_EQ(fgc::config_to_json(cfg)["camera_service"]["stream_buffers"], 4);
  EXPECT_EQ(fgc::config_to_json(cfg)["camera_service"]["packet_socket"], false);
}

TEST(Config, StreamBuffersRangeIsOneTo64) {
  std::string text = minimal("");
  text.replace(text.find("[camera_service]\n"), 17, "[camera_service]\nstream_buffers = 64\n");
  EXPECT_EQ(fgc::load_config_text(text, {}).camera_service.stream_buffers, 64);
  for (const char* bad : {"stream_buffers = 0", "stream_buffers = 65", "stream_buffers = -1", "stream_buffers = 2.0",
                          "stream_buffers = \"2\""}) {
    const std::string msg = service_error(bad);
    EXPECT_NE(msg.find("[camera_service] stream_buffers"), std::string::npos) << bad << ": " << msg;
  }
  EXPECT_NE(service_error("stream_buffers = 65").find("[1, 64]"), std::string::npos);
}

TEST(Config, PacketSocketIsABoolean) {
  std::string text = minimal("");
  text.replace(text.find("[camera_service]\n"), 17, "[camera_service]\npacket_socket = true\n");
  EXPECT_TRUE(fgc::load_config_text(text, {}).camera_service.packet_socket);
  for (const char* bad : {"packet_socket = 0", "packet_socket = \"false\""})
    EXPECT_NE(service_error(bad).find("[camera_service] packet_socket"), std::string::npos) << bad;
}

TEST(Config, StreamKeysHaveEnvironmentOverrides) {
  const auto cfg = fgc::load_config_text(
      minimal(""), {{"FGC_CAMERA_SERVICE__STREAM_BUFFERS", "3"}, {"FGC_CAMERA_SERVICE__PACKET_SOCKET", "False"}});
  EXPECT_EQ(cfg.camera_service.stream_buffers, 3);
  EXPECT_FALSE(cfg.camera_service.packet_socket);
  EXPECT_TRUE(
      fgc::load_config_text(minimal(""), {{"FGC_CAMERA_SERVICE__PACKET_SOCKET", "1"}}).camera_service.packet_socket);
  const std::string range = service_error("", {{"FGC_CAMERA_SERVICE__STREAM_BUFFERS", "100"}});
  EXPECT_NE(range.find("FGC_CAMERA_SERVICE__STREAM_BUFFERS"), std::string::npos) << range;
  const std::string word = service_error("", {{"FGC_CAMERA_SERVICE__PACKET_SOCKET", "maybe"}});
  EXPECT_NE(word.find("FGC_CAMERA_SERVICE__PACKET_SOCKET = \"maybe\""), std::string::npos) << word;
}

TEST(Config, ConfigJsonNamesEveryTableButNoSecretOrLocalCredentialPath) {
  const auto j = fgc::config_to_json(fgc::load_config_text(minimal("password = \"s3cret\""), {}));
  std::vector<std::string> broker;
  for (const auto& [k, v] : j.at("broker").items()) broker.push_back(k);
  EXPECT_EQ(broker, (std::vector<std::string>{"host", "keepalive_s", "port", "tls_ca", "tls_cert", "username"}));
  EXPECT_EQ(j.dump().find("s3cret"), std::string::npos);
  EXPECT_EQ(j.at("rig"), (nlohmann::json{{"name", "rig1"}}));
  EXPECT_EQ(j.at("logging"), (nlohmann::json{{"level", "INFO"}, {"format", "text"}}));
  EXPECT_EQ(j.at("camera_service").size(), 7u);
  EXPECT_EQ(j.at("camera_service").at("cameras").at(0).size(), 12u);
  EXPECT_EQ(j.at("camera_service").at("cameras").at(0).at("exposure_us"), 10000.0);
}
