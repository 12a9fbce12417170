// Purpose: unit tests of trigger orchestration: duplicates, label selection, offline and unknown cameras.
#include <gtest/gtest.h>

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
  EXPECT_TRUE(sink.errors.empty());  // an offline camera not asked for is not an error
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
