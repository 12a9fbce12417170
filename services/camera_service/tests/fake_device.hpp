// Purpose: an in-memory CameraDevice for unit tests: a feature table, a call log, scripted frames.
#pragma once

#include <atomic>
#include <chrono>
#include <deque>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "device.hpp"
#include "event_sink.hpp"

namespace fgc::test {

struct ScriptedFrame {
  FrameStatus status = FrameStatus::success;
  std::string status_name = "success";
  std::string pixel_format = "Mono8";
  std::int64_t width = 4, height = 2;
  std::string data = std::string(8, '\x11');
  std::uint64_t frame_id = 1;
};

class FakeDevice : public CameraDevice {
 public:
  FakeDevice() {
    strings = {{"TriggerSelector", "FrameStart"},
               {"TriggerMode", "Off"},
               {"TriggerSource", "Software"},
               {"AcquisitionMode", "Continuous"},
               {"PixelFormat", "Mono8"}};
    ints = {{"Width", 640}, {"Height", 480}, {"OffsetX", 0}, {"OffsetY", 0}, {"GevSCPSPacketSize", 1500},
            {"GainRaw", 0}};
    floats = {{"ExposureTimeAbs", 10000.0}};
    commands = {"AcquisitionStop", "TriggerSoftware"};
  }
  DeviceInfo info() const override { return {"Vendor", "Model", "SER1", "127.0.0.9", "Vendor-Model-SER1"}; }
  bool has_feature(const std::string& n) override {
    check_alive();
    return strings.count(n) || ints.count(n) || floats.count(n) || commands.count(n);
  }
  void set_string(const std::string& n, const std::string& v) override {
    check_alive();
    log.push_back(n + "=" + v);
    if (reject.count(n + "=" + v)) throw DeviceError(n + "=" + v + " rejected: fake");
    strings[n] = v;
  }
  std::string get_string(const std::string& n) override {
    check_alive();
    return strings.at(n);
  }
  void set_integer(const std::string& n, std::int64_t v) override {
    check_alive();
    log.push_back(n + "=" + std::to_string(v));
    if (reject.count(n + "=" + std::to_string(v))) throw DeviceError(n + "=" + std::to_string(v) + " rejected: fake");
    ints[n] = round_to.count(n) ? v / round_to[n] * round_to[n] : v;
  }
  std::int64_t get_integer(const std::string& n) override {
    check_alive();
    return ints.at(n);
  }
  void set_float(const std::string& n, double v) override {
    check_alive();
    log.push_back(n + "=" + std::to_string(static_cast<long long>(v)));
    floats[n] = v;
  }
  double get_float(const std::string& n) override {
    check_alive();
    return floats.at(n);
  }
  void execute(const std::string& n) override {
    check_alive();
    log.push_back(n + "()");
  }
  void disable_packet_size_negotiation() override { log.push_back("no-packet-size-negotiation"); }
  void start_streaming(const StreamOptions& options) override {
    check_alive();
    log.push_back("start");
    started_with = options;
    test_frame_pending = true;
  }
  void stop_streaming() override {}
  int flush_stale_buffers() override { return 0; }
  void software_trigger() override {
    // a GVCP call to a dead camera: it blocks, whatever the caller wants
    if (trigger_hang_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(trigger_hang_ms.load()));
    check_alive();
    ++triggers;
    underruns += underruns_per_trigger.load();
  }
  FrameStatus wait_frame(std::int64_t, const std::function<void(const FrameView&)>& use) override {
    check_alive();
    if (test_frame_pending) {  // the worker's test frame after start_streaming, not one of the scripted ones
      test_frame_pending = false;
      return silent_stream ? FrameStatus::timeout : FrameStatus::success;
    }
    if (frames.empty()) return FrameStatus::timeout;
    ScriptedFrame f = frames.front();
    frames.pop_front();
    FrameView v;
    v.status = f.status;
    v.status_name = f.status_name;
    v.data = f.data.data();
    v.size = f.data.size();
    v.width = f.width;
    v.height = f.height;
    v.pixel_format = f.pixel_format;
    v.frame_id = f.frame_id;
    v.device_timestamp_ns = 11;
    v.system_timestamp_ns = 22;
    use(v);
    return f.status;
  }
  StreamStats stream_stats() override { return {3, 1, 0, 0, underruns.load()}; }
  void probe() override {
    ++probes;
    check_alive();
  }
  bool control_lost() const override { return false; }
  void abandon() override {}

  void check_alive() const {
    if (dead) throw DeviceError("fake device gone");
  }

  std::map<std::string, std::string> strings;
  std::map<std::string, std::int64_t> ints;
  std::map<std::string, double> floats;
  std::set<std::string> commands;
  std::set<std::string> reject;
  std::map<std::string, std::int64_t> round_to;
  std::vector<std::string> log;
  std::deque<ScriptedFrame> frames;
  std::atomic<int> triggers{0};  // read by the test thread while the worker triggers
  int probes = 0;
  StreamOptions started_with{0, false};                 // what the worker asked start_streaming for
  std::atomic<std::uint64_t> underruns{0};              // the stream's underrun counter
  std::atomic<std::uint64_t> underruns_per_trigger{0};  // frames each trigger loses for want of a buffer
  bool silent_stream = false;                           // the test frame after start_streaming never arrives
  bool test_frame_pending = false;
  std::atomic<bool> dead{false};
  std::atomic<int> trigger_hang_ms{
      0};  // software_trigger blocks this long  // flipped by the test thread while the worker uses the device
};

// Records everything a worker would publish.
class RecordingSink : public EventSink {
 public:
  void frame(const std::string& label, const nlohmann::ordered_json& d) override {
    std::lock_guard<std::mutex> l(m);
    frames.push_back({label, d});
  }
  void error(const nlohmann::ordered_json& d) override {
    std::lock_guard<std::mutex> l(m);
    errors.push_back(d);
  }
  void camera_status(const std::string& label, const nlohmann::ordered_json& d) override {
    std::lock_guard<std::mutex> l(m);
    statuses.push_back({label, d});
  }
  std::mutex m;
  std::vector<std::pair<std::string, nlohmann::ordered_json>> frames, statuses;
  std::vector<nlohmann::ordered_json> errors;
};

}  // namespace fgc::test
