// Purpose: unit tests of the camera worker against the fake device: spool before event, failed frames
// never spooled, loss -> offline -> reconnect with settings re-applied.
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <thread>

#include "camera_worker.hpp"
#include "fake_device.hpp"
#include "spool.hpp"

namespace fs = std::filesystem;
using fgc::test::FakeDevice;
using fgc::test::ScriptedFrame;

namespace {
// Hands out fake devices; the test keeps a pointer to script them.
class FakeFactory : public fgc::DeviceFactory {
 public:
  std::unique_ptr<fgc::CameraDevice> open(const std::string&) override {
    std::lock_guard<std::mutex> l(m);
    ++opens;
    if (fail_opens > 0) {
      --fail_opens;
      throw fgc::DeviceError("no such camera (fake)");
    }
    auto d = std::make_unique<FakeDevice>();
    d->strings["PixelFormat"] = "Mono8";
    if (silent_opens > 0) {
      --silent_opens;
      d->silent_stream = true;
    }
    d->frames = next_frames;
    last = d.get();
    return d;
  }
  std::mutex m;
  std::atomic<int> opens{0};  // read by the test thread while the worker opens
  int fail_opens = 0;
  int silent_opens = 0;  // devices whose stream never delivers the test frame
  std::deque<ScriptedFrame> next_frames;
  FakeDevice* last = nullptr;
};

template <typename F>
bool eventually(F f, int ms = 3000) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
  while (std::chrono::steady_clock::now() < end) {
    if (f()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return f();
}

class WorkerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fgc-worker-test-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fgc::ensure_spool_dir(dir_.string());
    cfg_.label = "cam0";
    cfg_.device_id = "fake";
    cfg_.pixel_format = "Mono8";
    cfg_.width = 4;
    cfg_.height = 2;
    cfg_.frame_timeout_ms = 50;
  }
  void TearDown() override { fs::remove_all(dir_); }
  fgc::Trigger trig(const std::string& id) {
    fgc::Trigger t;
    t.capture_id = id;
    t.unix_ms = 1234;
    t.yaw_deg = 10;
    t.pitch_deg = 5;
    return t;
  }
  fs::path dir_;
  fgc::CameraConfig cfg_;
  FakeFactory factory_;
  fgc::test::RecordingSink sink_;
};
}  // namespace

TEST_F(WorkerTest, WholeFrameIsSpooledThenAnnounced) {
  ScriptedFrame f;
  f.data = "ABCDEFGH";
  f.frame_id = 77;
  factory_.next_frames = {f};
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  std::string why;
  ASSERT_TRUE(w.submit(trig("c1"), &why)) << why;
  ASSERT_TRUE(eventually([&] {
    std::lock_guard<std::mutex> l(sink_.m);
    return !sink_.frames.empty();
  }));
  w.stop();
  const auto& ev = sink_.frames[0].second;
  EXPECT_EQ(ev["spool_path"], (dir_ / "c1.cam0.frame").string());
  EXPECT_EQ(ev["frame_id"], 77);
  EXPECT_EQ(ev["yaw_deg"], 10.0);
  EXPECT_EQ(ev["serial"], "SER1");
  EXPECT_FALSE(ev.contains("gain_db"));  // unsupported on this device: left out, not invented
  const auto file = fgc::read_spool_file(ev["spool_path"].get<std::string>());
  EXPECT_EQ(file.pixels, "DHCGBFAE");  // rows ABCD, EFGH rotated 90 deg CCW: the last column first
  EXPECT_EQ(file.header["orientation"], "rot90ccw");
  EXPECT_EQ(file.header["width"], 4);  // the camera's geometry, not the rotated one
  EXPECT_EQ(file.header["capture_id"], "c1");
  EXPECT_EQ(w.status_data()["stats"]["frames"], 1);
}

TEST_F(WorkerTest, IncompleteTimeoutAndMismatchAreErrorsWithoutSpool) {
  ScriptedFrame bad;
  bad.status = fgc::FrameStatus::incomplete;
  bad.status_name = "missing_packets";
  ScriptedFrame wrong;
  wrong.width = 2;
  ScriptedFrame shortf;
  shortf.data = "ABC";
  factory_.next_frames = {bad, wrong, shortf};  // then: timeout
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  std::string why;
  for (const char* id : {"a", "b", "c", "d"}) ASSERT_TRUE(w.submit(trig(id), &why));
  ASSERT_TRUE(eventually([&] {
    std::lock_guard<std::mutex> l(sink_.m);
    return sink_.errors.size() >= 4;
  }));
  w.stop();
  EXPECT_EQ(sink_.errors[0]["code"], "camera.frame_incomplete");
  EXPECT_EQ(sink_.errors[0]["capture_id"], "a");
  EXPECT_EQ(sink_.errors[1]["code"], "camera.frame_mismatch");
  EXPECT_EQ(sink_.errors[2]["code"], "camera.frame_incomplete");
  EXPECT_EQ(sink_.errors[3]["code"], "camera.timeout");
  EXPECT_TRUE(sink_.frames.empty());
  EXPECT_TRUE(fs::is_empty(dir_));
  const auto st = w.status_data()["stats"];
  EXPECT_EQ(st["incomplete"], 3);
  EXPECT_EQ(st["timeouts"], 1);
}

TEST_F(WorkerTest, LostCameraGoesOfflineAndComesBackWithSettings) {
  factory_.fail_opens = 2;  // first attempts fail: backoff, then online
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  EXPECT_EQ(factory_.opens, 3);
  {
    std::lock_guard<std::mutex> l(factory_.m);
    factory_.last->dead = true;
    factory_.fail_opens = 1;
  }
  std::string why;
  ASSERT_TRUE(w.submit(trig("t1"), &why));
  ASSERT_TRUE(eventually([&] { return !w.online(); }));
  EXPECT_FALSE(w.submit(trig("t2"), &why));
  EXPECT_NE(why.find("offline"), std::string::npos);
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  {
    std::lock_guard<std::mutex> l(factory_.m);
    const auto& log = factory_.last->log;
    EXPECT_NE(std::find(log.begin(), log.end(), "TriggerMode=On"), log.end());  // re-applied on the new device
  }
  w.stop();
  const auto st = w.status_data();
  EXPECT_EQ(st["stats"]["reconnects"], 1);
  bool saw_offline = false;
  for (const auto& s : sink_.statuses) saw_offline |= !s.second["online"].get<bool>();
  EXPECT_TRUE(saw_offline);
  ASSERT_FALSE(sink_.errors.empty());
  EXPECT_EQ(sink_.errors[0]["code"], "camera.trigger_failed");
}

TEST_F(WorkerTest, SilentStreamIsReopenedAfterThreeTimeouts) {
  // the control channel answers, the stream never delivers: after 3 timeouts a fresh connection
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  std::string why;
  for (const char* id : {"s1", "s2"}) ASSERT_TRUE(w.submit(trig(id), &why)) << why;
  ASSERT_TRUE(eventually([&] {
    std::lock_guard<std::mutex> l(sink_.m);
    return sink_.errors.size() >= 2;
  }));
  EXPECT_EQ(factory_.opens, 1);  // two timeouts: still the first connection
  ASSERT_TRUE(w.submit(trig("s3"), &why)) << why;
  ASSERT_TRUE(eventually([&] { return factory_.opens >= 2 && w.online(); }));
  {
    std::lock_guard<std::mutex> l(factory_.m);
    const auto& log = factory_.last->log;
    EXPECT_NE(std::find(log.begin(), log.end(), "TriggerMode=On"), log.end());  // settings re-applied
  }
  w.stop();
  EXPECT_EQ(w.status_data()["stats"]["reconnects"], 1);
  EXPECT_EQ(w.status_data()["stats"]["timeouts"], 3);
}

TEST_F(WorkerTest, CameraWithSilentStreamIsNotOnlineUntilAFrameArrives) {
  factory_.silent_opens = 2;  // answers on the control channel, but the test frame never comes
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  EXPECT_EQ(factory_.opens, 3);
  w.stop();  // the worker thread is done with the sink: read it without a race
  bool reported = false;
  for (const auto& s : sink_.statuses)
    reported |= !s.second["online"].get<bool>() &&
                s.second.value("reason", std::string()).find("no test frame") != std::string::npos;
  EXPECT_TRUE(reported);
}

TEST_F(WorkerTest, IdleCameraThatVanishesIsMarkedOffline) {
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40, 100});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  {
    std::lock_guard<std::mutex> l(factory_.m);
    factory_.last->dead = true;
    factory_.fail_opens = 1000;
  }
  ASSERT_TRUE(eventually([&] { return !w.online(); }, 2000));  // no trigger needed
  w.stop();
  bool idle_reason = false;
  for (const auto& st : sink_.statuses)
    if (st.second.contains("reason"))
      idle_reason |= st.second["reason"].get<std::string>().find("idle") != std::string::npos;
  EXPECT_TRUE(idle_reason);
}

TEST_F(WorkerTest, StopInterruptsALongFrameWait) {
  cfg_.frame_timeout_ms = 60000;  // no frame will come; a stop must not wait for this
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40, 100000});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  std::string why;
  ASSERT_TRUE(w.submit(trig("long"), &why)) << why;
  ASSERT_TRUE(eventually([&] {
    std::lock_guard<std::mutex> l(factory_.m);
    return factory_.last->triggers >= 2;  // the test frame's trigger, then this capture's
  }));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(w.stop_within(t0 + std::chrono::seconds(10)));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));  // a hang check, not a timing
  ASSERT_FALSE(sink_.errors.empty());
  EXPECT_EQ(sink_.errors.back()["code"], "camera.offline");
  EXPECT_EQ(sink_.errors.back()["capture_id"], "long");
}

TEST_F(WorkerTest, StopWithinLeavesAThreadStuckInTheDeviceBehind) {
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40, 100000});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  {
    std::lock_guard<std::mutex> l(factory_.m);
    factory_.last->trigger_hang_ms = 1500;  // the next trigger blocks like GVCP against a dead camera
  }
  std::string why;
  ASSERT_TRUE(w.submit(trig("stuck"), &why)) << why;
  std::this_thread::sleep_for(std::chrono::milliseconds(100));  // let the worker enter the call
  EXPECT_FALSE(w.stop_within(std::chrono::steady_clock::now() + std::chrono::milliseconds(200)));
  // the detached thread still uses the worker: keep it alive until the call returns and the thread ends
  EXPECT_TRUE(eventually([&] { return w.status_data()["reason"] == "service stopped"; }, 5000));
}

TEST_F(WorkerTest, StreamIsStartedWithTheConfiguredBuffersAndSocket) {
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40}, nullptr, fgc::StreamOptions{2, false});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  {
    std::lock_guard<std::mutex> l(factory_.m);
    EXPECT_EQ(factory_.last->started_with.buffers, 2);
    EXPECT_FALSE(factory_.last->started_with.packet_socket);
  }
  w.stop();
}

TEST_F(WorkerTest, FrameLostForWantOfABufferIsATimeoutNamingTheUnderrun) {
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40, 100000}, nullptr, fgc::StreamOptions{1, true});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  {
    std::lock_guard<std::mutex> l(factory_.m);
    factory_.last->underruns_per_trigger = 1;  // the stream had no free buffer when the frame came
  }
  std::string why;
  ASSERT_TRUE(w.submit(trig("starved"), &why)) << why;
  ASSERT_TRUE(eventually([&] {
    std::lock_guard<std::mutex> l(sink_.m);
    return !sink_.errors.empty();
  }));
  w.stop();
  std::lock_guard<std::mutex> l(sink_.m);
  const auto& e = sink_.errors.front();
  EXPECT_EQ(e["code"], "camera.timeout");
  EXPECT_EQ(e["capture_id"], "starved");
  const std::string message = e["message"];
  EXPECT_NE(message.find("dropped 1 frame(s) with no free buffer"), std::string::npos) << message;
  EXPECT_NE(message.find("camera_service.stream_buffers from 1"), std::string::npos) << message;
  EXPECT_EQ(w.status_data()["stats"]["underruns"], 1);
  EXPECT_EQ(w.status_data()["stats"]["timeouts"], 1);
}

TEST_F(WorkerTest, TimeoutWithoutUnderrunDoesNotBlameTheBuffers) {
  fgc::CameraWorker w(cfg_, factory_, dir_.string(), sink_, {10, 40, 100000});
  w.start();
  ASSERT_TRUE(eventually([&] { return w.online(); }));
  std::string why;
  ASSERT_TRUE(w.submit(trig("late"), &why)) << why;
  ASSERT_TRUE(eventually([&] {
    std::lock_guard<std::mutex> l(sink_.m);
    return !sink_.errors.empty();
  }));
  w.stop();
  std::lock_guard<std::mutex> l(sink_.m);
  const std::string message = sink_.errors.front()["message"];
  EXPECT_EQ(sink_.errors.front()["code"], "camera.timeout");
  EXPECT_EQ(message.find("underrun"), std::string::npos) << message;
  EXPECT_EQ(w.status_data()["stats"]["underruns"], 0);
}
