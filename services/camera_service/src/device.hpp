// Purpose: the seam between camera logic and Aravis: an abstract device (features, stream, trigger,
// buffers) so settings order and capture logic are unit-tested without hardware.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

namespace fgc {

// A failure talking to the device (GenICam/GVCP error, feature rejected, control lost).
class DeviceError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct DeviceInfo {
  std::string vendor, model, serial, address, device_id;
};

enum class FrameStatus { success, timeout, incomplete };

// A received buffer, valid only during the callback of wait_frame.
struct FrameView {
  FrameStatus status = FrameStatus::timeout;
  std::string status_name;  // Aravis' buffer status name, for error messages
  const void* data = nullptr;
  std::size_t size = 0;  // bytes of image data in the buffer
  std::int64_t width = 0, height = 0;
  std::string pixel_format;  // "" if the device sent a format this service does not know
  std::int64_t x_padding = 0, y_padding = 0;
  std::uint64_t frame_id = 0, device_timestamp_ns = 0, system_timestamp_ns = 0;
};

// How a stream is received (docs/performance.md, target 5: each buffer is one payload of RSS).
struct StreamOptions {
  int buffers = 4;             // frame buffers queued on the stream
  bool packet_socket = false;  // GigE Vision: true lets Aravis use an AF_PACKET socket with a mapped ring
};

// underruns: frames the stream dropped because no buffer was free (Aravis' n_underruns).
struct StreamStats {
  std::uint64_t resent_packets = 0, missing_packets = 0, completed = 0, failures = 0, underruns = 0;
};

class CameraDevice {
 public:
  virtual ~CameraDevice() = default;
  virtual DeviceInfo info() const = 0;

  virtual bool has_feature(const std::string& name) = 0;
  virtual void set_string(const std::string& name, const std::string& value) = 0;
  virtual std::string get_string(const std::string& name) = 0;
  virtual void set_integer(const std::string& name, std::int64_t value) = 0;
  virtual std::int64_t get_integer(const std::string& name) = 0;
  virtual void set_float(const std::string& name, double value) = 0;
  virtual double get_float(const std::string& name) = 0;
  virtual void execute(const std::string& name) = 0;

  // GigE Vision transport: pin the packet size (no automatic negotiation) before streaming.
  virtual void disable_packet_size_negotiation() = 0;
  // Creates the stream with options.buffers buffers of the current payload size and starts acquisition.
  virtual void start_streaming(const StreamOptions& options) = 0;
  virtual void stop_streaming() = 0;
  // Re-queues any buffer already waiting (a late frame of an earlier trigger must not answer this one).
  virtual int flush_stale_buffers() = 0;
  virtual void software_trigger() = 0;
  // Waits up to timeout_ms for one buffer; the view is valid only inside `use`. Returns its status.
  virtual FrameStatus wait_frame(std::int64_t timeout_ms, const std::function<void(const FrameView&)>& use) = 0;
  virtual StreamStats stream_stats() = 0;
  // One uncached round trip on the control channel; throws DeviceError when the device does not answer.
  virtual void probe() = 0;
  // True once the transport reported the control channel lost (heartbeat failed).
  virtual bool control_lost() const = 0;
  // The device is gone: release it later without talking to it (no AcquisitionStop over a dead link).
  virtual void abandon() = 0;
};

class DeviceFactory {
 public:
  virtual ~DeviceFactory() = default;
  // Opens by IPv4 address, serial number, user id or Aravis device id. Throws DeviceError.
  virtual std::unique_ptr<CameraDevice> open(const std::string& device_id) = 0;
};

std::unique_ptr<DeviceFactory> make_aravis_factory();

}  // namespace fgc
