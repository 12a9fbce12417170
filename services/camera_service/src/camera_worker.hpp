// Purpose: one thread per camera: opens it, applies settings, captures on request (trigger -> buffer ->
// checks -> spool -> frame event), detects loss, and reconnects with backoff.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "config.hpp"
#include "device.hpp"
#include "event_sink.hpp"
#include "inbound.hpp"
#include "settings.hpp"
#include "spool.hpp"
#include "trigger.hpp"

namespace fgc {

// Reconnect backoff (doubling from initial to max) and the idle liveness probe interval.
struct Backoff {
  std::int64_t initial_ms = 500;
  std::int64_t max_ms = 10000;
  std::int64_t idle_probe_ms = 2000;  // an idle camera that vanished is noticed before the next trigger
};

struct CameraStats {
  std::uint64_t frames = 0, incomplete = 0, timeouts = 0, resent_packets = 0, missing_packets = 0, reconnects = 0,
                underruns = 0;
};

class CameraWorker final : public CaptureTarget {
 public:
  // quota: the spool's byte quota shared by every camera (nullptr: none); stream: [camera_service]
  // stream_buffers and packet_socket.
  CameraWorker(CameraConfig cfg, DeviceFactory& factory, std::string spool_dir, EventSink& sink, Backoff backoff = {},
               SpoolQuota* quota = nullptr, StreamOptions stream = {});
  ~CameraWorker() override;
  CameraWorker(const CameraWorker&) = delete;
  CameraWorker& operator=(const CameraWorker&) = delete;

  void start();
  // Ask the worker thread to finish; stop() also waits for it. The service asks every worker first, so
  // cameras that are already gone time out in parallel rather than one after another.
  void request_stop();
  void stop();  // joins the thread; the camera is released
  // Bounded stop: waits until `deadline` for the thread to finish (a dead camera can hold an Aravis call
  // for seconds). False: the thread was left running (detached) and this object must outlive the
  // process, which then exits without destroying it.
  bool stop_within(std::chrono::steady_clock::time_point deadline);

  const std::string& label() const { return cfg_.label; }
  bool online() const { return online_.load(); }
  // Queues one capture; false (and nothing queued) when the camera is offline or its queue is full.
  bool submit(const Trigger& t, std::string* why);
  nlohmann::ordered_json status_data() const;
  // True once since the last call if stats changed (for the periodic status refresh).
  bool take_dirty() { return dirty_.exchange(false); }

  const std::string& target_label() const override { return label(); }
  bool target_online() const override { return online(); }
  bool target_submit(const Trigger& t, std::string* why) override { return submit(t, why); }

 private:
  void run();
  bool connect();
  void go_offline(const std::string& reason, bool abandon);
  void capture(const Trigger& t);
  void handle_frame(const Trigger& t, const FrameView& v);
  // Folds the stream's counters into stats_; returns the underruns of this stream so far.
  std::uint64_t update_stream_stats();
  void publish_status();
  void sleep_interruptible(std::int64_t ms);
  // wait_frame in slices, so that a stop request never waits for a whole frame timeout.
  FrameStatus wait_frame_interruptible(CameraDevice& dev, std::int64_t timeout_ms,
                                       const std::function<void(const FrameView&)>& use);
  void report(const char* code, const std::string& message, const std::string& capture_id);

  CameraConfig cfg_;
  DeviceFactory& factory_;
  std::string spool_dir_;
  EventSink& sink_;
  Backoff backoff_;
  SpoolQuota* quota_;
  StreamOptions stream_;
  int bytes_per_pixel_ = 1;

  std::unique_ptr<CameraDevice> dev_;  // used by the worker thread only
  static constexpr int kTimeoutsBeforeReopen = 3;
  int consecutive_timeouts_ = 0;  // worker thread only
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  std::atomic<bool> online_{false};
  std::atomic<bool> dirty_{false};
  bool finished_ = false;   // run() returned (guarded by mutex_)
  bool abandoned_ = false;  // stop_within gave up on the thread

  mutable std::mutex mutex_;  // guards everything below
  std::condition_variable cv_;
  std::deque<Trigger> jobs_;
  DeviceInfo info_;
  AppliedSettings applied_;
  CameraStats stats_;
  StreamStats stream_base_;  // totals of earlier streams (a reconnect starts a new stream)
  std::string reason_;
  bool ever_online_ = false;
};

}  // namespace fgc
