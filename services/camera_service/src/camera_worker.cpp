#include "camera_worker.hpp"

#include <chrono>
#include <cstring>
#include <vector>

#include "events.hpp"
#include "log.hpp"
#include "rotate.hpp"
#include "spool.hpp"

namespace fgc {
namespace {
constexpr const char* kLog = "camera";
constexpr std::size_t kMaxQueuedJobs = 16;
}  // namespace

CameraWorker::CameraWorker(CameraConfig cfg, DeviceFactory& factory, std::string spool_dir, EventSink& sink,
                           Backoff backoff, SpoolQuota* quota, StreamOptions stream)
    : cfg_(std::move(cfg)),
      factory_(factory),
      spool_dir_(std::move(spool_dir)),
      sink_(sink),
      backoff_(backoff),
      quota_(quota),
      stream_(stream) {
  pixel_format_bytes(cfg_.pixel_format, bytes_per_pixel_);
  reason_ = "not connected yet";
}

CameraWorker::~CameraWorker() {
  if (!abandoned_) stop();
}

void CameraWorker::start() {
  stopping_ = false;
  thread_ = std::thread([this] { run(); });
}

void CameraWorker::request_stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);  // no lost wake-up between the predicate and the wait
    stopping_ = true;
  }
  cv_.notify_all();
}

void CameraWorker::stop() {
  request_stop();
  if (thread_.joinable()) thread_.join();
}

bool CameraWorker::stop_within(std::chrono::steady_clock::time_point deadline) {
  request_stop();
  if (!thread_.joinable()) return true;
  bool finished = false;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    finished = cv_.wait_until(lock, deadline, [&] { return finished_; });
  }
  if (finished) {
    thread_.join();
    return true;
  }
  log::error(kLog, cfg_.label + ": the camera thread did not finish in time (an Aravis call on a dead camera?); " +
                       "leaving it behind");
  abandoned_ = true;
  thread_.detach();
  return false;
}

FrameStatus CameraWorker::wait_frame_interruptible(CameraDevice& dev, std::int64_t timeout_ms,
                                                   const std::function<void(const FrameView&)>& use) {
  constexpr std::int64_t kSliceMs = 200;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (true) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0 || stopping_) return FrameStatus::timeout;
    const FrameStatus st = dev.wait_frame(std::min(left, kSliceMs), use);
    if (st != FrameStatus::timeout) return st;
  }
}

bool CameraWorker::submit(const Trigger& t, std::string* why) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!online_) {
    if (why != nullptr) *why = "camera " + cfg_.label + " is offline: " + reason_;
    return false;
  }
  if (jobs_.size() >= kMaxQueuedJobs) {
    if (why != nullptr) *why = "camera " + cfg_.label + " has " + std::to_string(jobs_.size()) + " captures queued";
    return false;
  }
  jobs_.push_back(t);
  cv_.notify_all();
  return true;
}

nlohmann::ordered_json CameraWorker::status_data() const {
  std::lock_guard<std::mutex> lock(mutex_);
  nlohmann::ordered_json d;
  d["label"] = cfg_.label;
  d["online"] = online_.load();
  d["device_id"] = cfg_.device_id;
  if (!info_.model.empty()) d["model"] = info_.model;
  if (!info_.vendor.empty()) d["vendor"] = info_.vendor;
  if (!info_.serial.empty()) d["serial"] = info_.serial;
  if (!info_.address.empty()) d["address"] = info_.address;
  if (!online_) d["reason"] = truncate_utf8(reason_, 512);
  if (ever_online_) d["settings"] = applied_.to_json();
  if (quota_ != nullptr) d["spool_full"] = quota_->full();
  d["stats"] = {{"frames", stats_.frames},
                {"incomplete", stats_.incomplete},
                {"timeouts", stats_.timeouts},
                {"resent_packets", stats_.resent_packets},
                {"missing_packets", stats_.missing_packets},
                {"underruns", stats_.underruns},
                {"reconnects", stats_.reconnects}};
  return d;
}

void CameraWorker::publish_status() {
  dirty_ = false;
  sink_.camera_status(cfg_.label, status_data());
}

void CameraWorker::report(const char* code, const std::string& message, const std::string& capture_id) {
  log::warning(kLog, cfg_.label + ": " + code + ": " + message, {{"capture_id", capture_id}});
  sink_.error(error_data(code, cfg_.label + ": " + message, "", "", -1, capture_id));
}

void CameraWorker::sleep_interruptible(std::int64_t ms) {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait_for(lock, std::chrono::milliseconds(ms), [&] { return stopping_.load(); });
}

bool CameraWorker::connect() {
  try {
    auto dev = factory_.open(cfg_.device_id);
    const DeviceInfo info = dev->info();
    log::info(kLog, cfg_.label + ": opened " + info.vendor + " " + info.model + " serial " + info.serial + " at " +
                        info.address + "; applying settings");
    AppliedSettings applied = apply_settings(*dev, cfg_, cfg_.label);
    dev->start_streaming(stream_);
    // Online means frames arrive, not only that the control channel answers: one test frame proves the
    // stream (a camera whose GVSP never reaches us would otherwise time out every capture).
    dev->software_trigger();
    if (wait_frame_interruptible(*dev, cfg_.frame_timeout_ms, [](const FrameView&) {}) == FrameStatus::timeout)
      throw DeviceError("settings applied, but no test frame arrived within " + std::to_string(cfg_.frame_timeout_ms) +
                        " ms (stream silent)");
    {
      std::lock_guard<std::mutex> lock(mutex_);
      info_ = info;
      applied_ = std::move(applied);
      if (ever_online_) ++stats_.reconnects;
      ever_online_ = true;
      reason_.clear();
      jobs_.clear();  // captures requested while offline were already refused
      online_ = true;
    }
    dev_ = std::move(dev);
    log::info(kLog, cfg_.label + ": online");
    publish_status();
    return true;
  } catch (const std::exception& e) {
    bool changed = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      changed = reason_ != e.what();
      reason_ = e.what();
    }
    if (changed) {
      log::warning(kLog, cfg_.label + ": cannot bring the camera online: " + e.what());
      publish_status();
    }
    return false;
  }
}

void CameraWorker::go_offline(const std::string& reason, bool abandon) {
  if (dev_) {
    update_stream_stats();
    if (abandon) dev_->abandon();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stream_base_.resent_packets = stats_.resent_packets;
      stream_base_.missing_packets = stats_.missing_packets;
      stream_base_.underruns = stats_.underruns;
    }
    dev_.reset();
  }
  std::deque<Trigger> dropped;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    online_ = false;
    reason_ = reason;
    dropped.swap(jobs_);
  }
  log::warning(kLog, cfg_.label + ": offline: " + reason);
  for (const auto& t : dropped)
    report(error_code::kCameraOffline, "camera went offline before this capture: " + reason, t.capture_id);
  publish_status();
}

void CameraWorker::run() {
  std::int64_t delay = backoff_.initial_ms;
  auto last_contact = std::chrono::steady_clock::now();
  while (!stopping_) {
    if (!dev_) {
      if (connect()) {
        delay = backoff_.initial_ms;
        last_contact = std::chrono::steady_clock::now();
        continue;
      }
      sleep_interruptible(delay);
      delay = std::min(delay * 2, backoff_.max_ms);
      continue;
    }
    std::optional<Trigger> job;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait_for(lock, std::chrono::milliseconds(250), [&] { return stopping_.load() || !jobs_.empty(); });
      if (!jobs_.empty()) {
        job = std::move(jobs_.front());
        jobs_.pop_front();
      }
    }
    if (stopping_) break;
    if (dev_->control_lost()) {
      go_offline("control channel lost (heartbeat failed)", true);
      continue;
    }
    if (job) {
      capture(*job);
      last_contact = std::chrono::steady_clock::now();
    } else if (std::chrono::steady_clock::now() - last_contact >= std::chrono::milliseconds(backoff_.idle_probe_ms)) {
      try {
        dev_->probe();
        last_contact = std::chrono::steady_clock::now();
      } catch (const DeviceError& e) {
        go_offline(std::string("no answer while idle: ") + e.what(), true);
      }
    }
  }
  if (dev_) {
    update_stream_stats();
    dev_.reset();
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    online_ = false;
    reason_ = "service stopped";
    finished_ = true;
    // Under the lock: once stop_within (or anyone) sees finished_, this thread touches the object no more.
    cv_.notify_all();
  }
}

std::uint64_t CameraWorker::update_stream_stats() {
  if (!dev_) return 0;
  const StreamStats s = dev_->stream_stats();
  std::lock_guard<std::mutex> lock(mutex_);
  const auto resent = stream_base_.resent_packets + s.resent_packets;
  const auto missing = stream_base_.missing_packets + s.missing_packets;
  const auto underruns = stream_base_.underruns + s.underruns;
  if (resent != stats_.resent_packets || missing != stats_.missing_packets || underruns != stats_.underruns)
    dirty_ = true;
  stats_.resent_packets = resent;
  stats_.missing_packets = missing;
  stats_.underruns = underruns;
  return s.underruns;
}

void CameraWorker::capture(const Trigger& t) {
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  const std::uint64_t underruns_before = update_stream_stats();
  try {
    const int stale = dev_->flush_stale_buffers();
    if (stale > 0) log::debug(kLog, cfg_.label + ": dropped " + std::to_string(stale) + " stale buffer(s)");
    dev_->software_trigger();
  } catch (const DeviceError& e) {
    report(error_code::kCameraTriggerFailed, e.what(), t.capture_id);
    go_offline(std::string("trigger failed: ") + e.what(), true);
    return;
  }
  FrameStatus st = FrameStatus::timeout;
  try {
    st = wait_frame_interruptible(*dev_, cfg_.frame_timeout_ms, [&](const FrameView& v) {
      if (v.status == FrameStatus::success)
        handle_frame(t, v);
      else {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          ++stats_.incomplete;
        }
        report(error_code::kCameraFrameIncomplete,
               "frame " + std::to_string(v.frame_id) + " not whole (buffer status " + v.status_name + "); not spooled",
               t.capture_id);
      }
    });
  } catch (const DeviceError& e) {
    report(error_code::kCameraStreamFailed, e.what(), t.capture_id);
    go_offline(std::string("stream failed: ") + e.what(), true);
    return;
  }
  const std::uint64_t underruns = update_stream_stats() - underruns_before;
  dirty_ = true;
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(clock::now() - t0).count();
  if (st == FrameStatus::timeout && stopping_) {  // interrupted by a stop: no probe of a camera that may be gone
    report(error_code::kCameraOffline, "the service stopped before the frame arrived", t.capture_id);
    return;
  }
  if (st == FrameStatus::timeout) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++stats_.timeouts;
    }
    // A frame that found no free buffer was dropped by the stream: say so, it is the config's to fix.
    const std::string underrun_note =
        underruns == 0 ? std::string()
                       : "; the stream dropped " + std::to_string(underruns) +
                             " frame(s) with no free buffer (underrun: raise camera_service.stream_buffers from " +
                             std::to_string(stream_.buffers) + ")";
    report(error_code::kCameraTimeout,
           "no frame within " + std::to_string(cfg_.frame_timeout_ms) + " ms" + underrun_note, t.capture_id);
    // A timeout may mean the camera is gone: probe the control channel before the next capture.
    try {
      dev_->probe();
    } catch (const DeviceError& e) {
      go_offline(std::string("no answer after a frame timeout: ") + e.what(), true);
      return;
    }
    // It answers but its stream stays silent (seen with a fake camera whose GVSP never arrived):
    // a fresh connection with a new stream is the only cure, so treat it as lost and reopen.
    if (++consecutive_timeouts_ >= kTimeoutsBeforeReopen) {
      consecutive_timeouts_ = 0;
      go_offline("no frame for " + std::to_string(kTimeoutsBeforeReopen) +
                     " triggers in a row while the control channel answers; reopening the stream",
                 true);
    }
    return;
  }
  consecutive_timeouts_ = 0;
  log::debug(kLog, cfg_.label + ": capture " + t.capture_id + " took " + std::to_string(ms) + " ms");
}

void CameraWorker::handle_frame(const Trigger& t, const FrameView& v) {
  const std::size_t row = static_cast<std::size_t>(cfg_.width) * bytes_per_pixel_;
  const std::size_t expected = row * static_cast<std::size_t>(cfg_.height);
  auto reject = [&](const char* code, const std::string& why) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++stats_.incomplete;
    }
    report(code, "frame " + std::to_string(v.frame_id) + ": " + why + "; not spooled", t.capture_id);
  };
  if (v.width != cfg_.width || v.height != cfg_.height || v.pixel_format != cfg_.pixel_format) {
    reject(error_code::kCameraFrameMismatch, "got " + std::to_string(v.width) + "x" + std::to_string(v.height) + " " +
                                                 (v.pixel_format.empty() ? "unknown format" : v.pixel_format) +
                                                 ", configured " + std::to_string(cfg_.width) + "x" +
                                                 std::to_string(cfg_.height) + " " + cfg_.pixel_format);
    return;
  }
  const std::size_t stride = row + static_cast<std::size_t>(v.x_padding);
  const std::size_t needed = stride * (static_cast<std::size_t>(cfg_.height) - 1) + row;
  if (v.data == nullptr || v.size < needed) {
    reject(error_code::kCameraFrameIncomplete,
           "buffer holds " + std::to_string(v.size) + " bytes, " + std::to_string(expected) + " expected");
    return;
  }
  // the spool holds the frame rotated 90 deg CCW, rows without padding: the rig's stored orientation,
  // made here in the one copy of the pixels (the encoder-worker then encodes them as they are)
  const auto* src = static_cast<const unsigned char*>(v.data);
  const PixelFill rotate = [&](unsigned char* dst) {
    rotate_ccw(src, stride, cfg_.width, cfg_.height, bytes_per_pixel_, dst);
  };

  nlohmann::ordered_json h;
  std::string serial;
  std::optional<double> exposure, gain;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    serial = info_.serial;
    exposure = applied_.exposure_us;
    gain = applied_.gain_db;
  }
  h["capture_id"] = t.capture_id;
  h["label"] = cfg_.label;
  h["width"] = v.width;
  h["height"] = v.height;
  h["pixel_format"] = v.pixel_format;
  h["unix_ms"] = t.unix_ms;
  h["yaw_deg"] = t.yaw_deg;
  h["pitch_deg"] = t.pitch_deg;
  h["frame_id"] = v.frame_id;
  h["device_timestamp_ns"] = v.device_timestamp_ns;
  h["system_timestamp_ns"] = v.system_timestamp_ns;
  if (exposure) h["exposure_us"] = *exposure;
  if (gain) h["gain_db"] = *gain;
  h["payload_bytes"] = expected;
  h["serial"] = truncate_utf8(serial, 64);
  h["orientation"] = kOrientationRot90Ccw;

  // The file's size, within a few bytes: magic, length, the header text (dumped again when written).
  const std::uint64_t file_bytes = registry::kSpoolPrefixBytes + h.dump().size() + expected;
  if (quota_ != nullptr && !quota_->reserve(file_bytes)) {
    report(error_code::kSpoolFull,
           "spool at its quota of " + std::to_string(quota_->max_bytes()) + " bytes: frame " +
               std::to_string(v.frame_id) + " of capture " + t.capture_id + " (" + std::to_string(file_bytes) +
               " bytes) not written",
           t.capture_id);
    return;
  }
  std::string path;
  try {
    path = write_spool_file(spool_dir_, t.capture_id, cfg_.label, h, expected, rotate);
  } catch (const SpoolError& e) {
    if (quota_ != nullptr) quota_->release(file_bytes);
    report(e.code(), e.what(), t.capture_id);
    return;
  }
  if (quota_ != nullptr) quota_->release(file_bytes);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++stats_.frames;
  }
  h["spool_path"] = path;
  sink_.frame(cfg_.label, h);  // only after the rename: the file is whole when the event arrives
}

}  // namespace fgc
