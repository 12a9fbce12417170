// Purpose: unit tests of trigger orchestration: duplicates, label selection, offline and unknown cameras.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "fake_device.hpp"
#include "trigger.hpp"

namespace {
class StubTarget : public fgc::CaptureTarget {
 public:
  StubTarget(std::string l, bool on) : label(std::move(l)), online(on) {}
  const std::string& target_label() const override { return label; }
  bool target_online() const override { return online; }
  bool target_submit(const fgc::Trigger& t, std::string* why) override {
    if (!online) {
      *why = label + " offline";
      return false;
    }
    got.push_back(t.capture_id);
    return true;
  }
  std::string label;
  bool online;
  std::vector<std::string> got;
};
fgc::Trigger trig(const std::string& id, std::vector<std::string> labels = {}) {
  fgc::Trigger t;
  t.capture_id = id;
  t.labels = std::move(labels);
  return t;
}
}  // namespace

TEST(RecentIds, IsBounded) {
  fgc::RecentIds r(3);
  EXPECT_TRUE(r.insert("a"));
  EXPECT_FALSE(r.insert("a"));
  EXPECT_TRUE(r.insert("b"));
  EXPECT_TRUE(r.insert("c"));
  EXPECT_TRUE(r.insert("d"));  // forgets "a"
  EXPECT_EQ(r.size(), 3u);
  EXPECT_TRUE(r.insert("a"));
  EXPECT_FALSE(r.insert("d"));
}

TEST(Orchestrator, FansOutToOnlineCamerasAndDropsDuplicates) {
  StubTarget a("cam0", true), b("cam1", true), c("cam2", false);
  fgc::test::RecordingSink sink;
  fgc::TriggerOrchestrator o({&a, &b, &c}, sink);
  EXPECT_EQ(o.handle(trig("x1")), 2);
  EXPECT_EQ(o.handle(trig("x1")), 0);
  EXPECT_EQ(a.got, std::vector<std::string>{"x1"});
  EXPECT_EQ(b.got, std::vector<std::string>{"x1"});
  EXPECT_TRUE(c.got.empty());
  // the repeat is refused with an error (no image overwritten); an offline camera not asked for is no error
  ASSERT_EQ(sink.errors.size(), 1u);
  EXPECT_EQ(sink.errors[0]["code"], "camera.duplicate_capture");
  EXPECT_EQ(sink.errors[0]["capture_id"], "x1");
}

TEST(RecentIds, SurviveARestartThroughTheirFileWhichStaysBounded) {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("fgc-ids-" + std::to_string(::getpid()) + ".txt")).string();
  std::filesystem::remove(path);
  {
    fgc::RecentIds r(3, path);
    for (const char* id : {"a", "b", "c", "d", "e", "f", "g"}) EXPECT_TRUE(r.insert(id));
  }
  fgc::RecentIds again(3, path);  // a restart: the last three are remembered, older ones forgotten
  EXPECT_EQ(again.size(), 3u);
  EXPECT_FALSE(again.insert("g"));
  EXPECT_FALSE(again.insert("e"));
  EXPECT_TRUE(again.insert("a"));
  std::ifstream in(path);
  std::size_t lines = 0;
  for (std::string l; std::getline(in, l);) ++lines;
  EXPECT_LE(lines, 6u + 1u);                            // rewritten whenever it reaches twice the capacity
  { std::ofstream(path, std::ios::app) << "torn-li"; }  // a crash mid-line: skipped or kept, never fatal
  fgc::RecentIds third(3, path);
  EXPECT_FALSE(third.insert("a"));
  std::filesystem::remove(path);
}

TEST(Orchestrator, NamedLabels) {
  StubTarget a("cam0", true), b("cam1", true), c("cam2", false);
  fgc::test::RecordingSink sink;
  fgc::TriggerOrchestrator o({&a, &b, &c}, sink);
  EXPECT_EQ(o.handle(trig("x2", {"cam1", "cam2", "nope", "cam1"})), 1);
  EXPECT_EQ(b.got, std::vector<std::string>{"x2"});
  EXPECT_TRUE(a.got.empty());
  ASSERT_EQ(sink.errors.size(), 2u);
  EXPECT_EQ(sink.errors[0]["code"], "camera.unknown_label");
  EXPECT_EQ(sink.errors[1]["code"], "camera.offline");
  EXPECT_EQ(sink.errors[1]["capture_id"], "x2");
}

TEST(Orchestrator, NoCameraOnline) {
  StubTarget a("cam0", false);
  fgc::test::RecordingSink sink;
  fgc::TriggerOrchestrator o({&a}, sink);
  EXPECT_EQ(o.handle(trig("x3")), 0);
  ASSERT_EQ(sink.errors.size(), 1u);
  EXPECT_EQ(sink.errors[0]["code"], "camera.none_online");
}
