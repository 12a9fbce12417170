// The config contract: the TOML as JSON (with the environment overrides written in) against the schemas
// generated from the Python models, every problem named by table and key (and value).
#include <gtest/gtest.h>

#include <fstream>
#include <iterator>
#include <string>

#include "config_schema.hpp"

namespace {
std::vector<std::string> problems_of(const std::string& toml) {
  return fgc::config_schema_problems(fgc::toml_text_to_json(toml));
}
std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + "\n";
  return s;
}
const char* kCamera =
    "[camera_service]\n[[camera_service.cameras]]\nlabel = \"c\"\ndevice_id = \"127.0.0.9\"\n"
    "pixel_format = \"Mono8\"\nwidth = 8\nheight = 8\n";
}  // namespace

TEST(ConfigSchema, ShippedConfigsAreValid) {
  for (const char* name : {"sim.toml", "rig.example.toml"}) {
    const auto doc = fgc::toml_file_to_json(std::string(FGC_SCHEMA_DIR) + "/../config/" + name);
    EXPECT_EQ(joined(fgc::config_schema_problems(doc)), "") << name;
  }
  EXPECT_EQ(joined(problems_of(kCamera)), "");
}

TEST(ConfigSchema, EveryProblemIsNamedByTableKeyAndValue) {
  const std::string bad = std::string("[rig]\nname = \"no spaces\"\n[broker]\nport = 70000\nuser = \"x\"\n") +
                          "[logging]\nlevel = \"LOUD\"\n" + kCamera + "exposure = 2000.0\npixel_format2 = 1\n";
  const std::string all = joined(problems_of(bad));
  for (const char* needle :
       {"[rig] name = \"no spaces\"", "[broker] port = 70000", "[broker] user = \"x\": unknown key",
        "[logging] level = \"LOUD\"", "[camera_service] cameras[0].exposure = 2000.0: unknown key"})
    EXPECT_NE(all.find(needle), std::string::npos) << needle << " not in\n" << all;
}

TEST(ConfigSchema, TypesAndRangesComeFromThePythonModels) {
  std::string s = kCamera;
  s.replace(s.find("width = 8"), 9, "width = \"8\"");
  EXPECT_NE(joined(problems_of(s)).find("cameras[0].width = \"8\""), std::string::npos) << joined(problems_of(s));
  std::string cmd = kCamera;
  cmd.replace(cmd.find("label = \"c\""), 11, "label = \"cmd\"");
  EXPECT_NE(joined(problems_of(cmd)).find("label = \"cmd\""), std::string::npos);
  EXPECT_NE(joined(problems_of(std::string(kCamera) + "[camera_service.extra]\n"))
                .find("[camera_service] extra: unknown key"),
            std::string::npos);
  EXPECT_NE(joined(problems_of("[camera_service]\nspool_max_bytes = 0\ncameras = []\n")).find("spool_max_bytes = 0"),
            std::string::npos);
  const std::string stream = joined(problems_of("[camera_service]\nstream_buffers = 65\npacket_socket = \"yes\"\n" +
                                                std::string(kCamera).substr(17)));
  EXPECT_NE(stream.find("stream_buffers = 65"), std::string::npos) << stream;
  EXPECT_NE(stream.find("packet_socket = \"yes\""), std::string::npos) << stream;
  EXPECT_EQ(joined(problems_of("[camera_service]\nstream_buffers = 2\npacket_socket = false\n" +
                               std::string(kCamera).substr(17))),
            "");
  EXPECT_FALSE(problems_of("[rig]\n").empty());  // no [camera_service]: its cameras are required
}

TEST(ConfigSchema, EnvironmentOverridesAreCheckedByTheSameSchema) {
  const fgc::Env env = {{"FGC_BROKER__PORT", "70000"},
                        {"FGC_CAMERA_SERVICE__PACKET_SOCKET", "off"},
                        {"FGC_CAMERA_SERVICE__STREAM_BUFFERS", "x"}};
  const auto doc = fgc::with_env_overrides(fgc::toml_text_to_json(kCamera), env);
  EXPECT_EQ(doc["broker"]["port"], 70000);
  EXPECT_EQ(doc["camera_service"]["packet_socket"], false);
  const std::string all = joined(fgc::config_schema_problems(doc, env));
  EXPECT_NE(all.find("[broker] port = 70000: must be an integer in [1, 65535] (from FGC_BROKER__PORT = \"70000\")"),
            std::string::npos)
      << all;
  EXPECT_NE(all.find("stream_buffers = \"x\": must be an integer in [1, 64] (from FGC_CAMERA_SERVICE__STREAM_BUFFERS"),
            std::string::npos)
      << all;
  EXPECT_EQ(all.find("packet_socket"), std::string::npos) << all;
  EXPECT_THROW(fgc::with_env_overrides(doc, {{"FGC_BROKER__PORTS", "1"}}), fgc::ConfigError);
}

TEST(ConfigSchema, TheEmbeddedSchemasAreTheGeneratedFiles) {
  for (const auto& s : fgc::config_model::kSchemas) {
    std::ifstream in(std::string(FGC_SCHEMA_DIR) + "/config/" + s.table + ".json");
    const std::string file((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    EXPECT_EQ(file, s.text) << s.table;
  }
}

TEST(ConfigSchema, EachProblemSaysWhatTheKeyMustBe) {
  std::string s = kCamera;
  s.replace(s.find("height = 8"), 10, "height = 8\ngain_db = nan\noffset_x = 1.5\nlabel2 = 1");
  const std::string all = joined(problems_of("[logging]\nlevel = \"debug\"\n[broker]\nhost = \"\"\n" + s));
  for (const char* needle :
       {"[logging] level = \"debug\": must be one of DEBUG, INFO, WARNING, ERROR",
        "[broker] host = \"\": must be a non-empty string", "cameras[0].gain_db = \"nan\": must be a finite number in",
        "cameras[0].offset_x = 1.5: must be an integer in [0, 65535]", "cameras[0].label2 = 1: unknown key"})
    EXPECT_NE(all.find(needle), std::string::npos) << needle << " not in\n" << all;
  std::string cmd = kCamera;
  cmd.replace(cmd.find("label = \"c\""), 11, "label = \"cmd\"");
  EXPECT_NE(joined(problems_of(cmd)).find("\"cmd\" is reserved"), std::string::npos) << joined(problems_of(cmd));
  EXPECT_NE(joined(problems_of("[camera_service]\n")).find("[camera_service] cameras: is required"), std::string::npos);
}
