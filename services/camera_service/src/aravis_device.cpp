// Purpose: the Aravis 0.8 implementation of the CameraDevice seam (GigE Vision cameras and the fake camera).
#include <arpa/inet.h>
#include <arv.h>

#include <algorithm>
#include <atomic>
#include <mutex>
#include <vector>

#include "device.hpp"
#include "gobject_ptr.hpp"
#include "log.hpp"

namespace fgc {
namespace {

constexpr const char* kLog = "aravis";

// Aravis' device list is process-global; opening is rare, so serialise it.
std::mutex g_open_mutex;

const char* status_name(ArvBufferStatus s) {
  switch (s) {
    case ARV_BUFFER_STATUS_SUCCESS: return "success";
    case ARV_BUFFER_STATUS_CLEARED: return "cleared";
    case ARV_BUFFER_STATUS_TIMEOUT: return "timeout";
    case ARV_BUFFER_STATUS_MISSING_PACKETS: return "missing_packets";
    case ARV_BUFFER_STATUS_WRONG_PACKET_ID: return "wrong_packet_id";
    case ARV_BUFFER_STATUS_SIZE_MISMATCH: return "size_mismatch";
    case ARV_BUFFER_STATUS_FILLING: return "filling";
    case ARV_BUFFER_STATUS_ABORTED: return "aborted";
    default: return "unknown";
  }
}

std::string format_name(ArvPixelFormat f) {
  switch (f) {
    case ARV_PIXEL_FORMAT_MONO_8: return "Mono8";
    case ARV_PIXEL_FORMAT_MONO_16: return "Mono16";
    case ARV_PIXEL_FORMAT_BAYER_GR_8: return "BayerGR8";
    case ARV_PIXEL_FORMAT_BAYER_RG_8: return "BayerRG8";
    case ARV_PIXEL_FORMAT_BAYER_GB_8: return "BayerGB8";
    case ARV_PIXEL_FORMAT_BAYER_BG_8: return "BayerBG8";
    case ARV_PIXEL_FORMAT_RGB_8_PACKED: return "RGB8";
    default: return "";
  }
}

std::string str_or_empty(const char* s) { return s != nullptr ? s : ""; }

bool is_ipv4(const std::string& s) {
  in_addr a{};
  return inet_pton(AF_INET, s.c_str(), &a) == 1;
}

// The stream socket's receive buffer: four frames, at least 4 MiB.
gint socket_buffer_bytes(guint payload) {
  constexpr guint64 kFloor = 4u << 20;
  const guint64 want = std::max<guint64>(kFloor, 4ull * payload);
  return static_cast<gint>(std::min<guint64>(want, G_MAXINT));
}

class AravisDevice final : public CameraDevice {
 public:
  explicit AravisDevice(ArvCamera* camera) : camera_(camera) {
    device_ = arv_camera_get_device(camera_.get());  // transfer none: owned by the camera
    if (device_ != nullptr)
      lost_handler_ = g_signal_connect(device_, "control-lost", G_CALLBACK(&AravisDevice::on_control_lost), this);
    GErrorHolder e;
    info_.vendor = str_or_empty(arv_camera_get_vendor_name(camera_.get(), e.out()));
    info_.model = str_or_empty(arv_camera_get_model_name(camera_.get(), e.out()));
    info_.serial = str_or_empty(arv_camera_get_device_serial_number(camera_.get(), e.out()));
    info_.device_id = str_or_empty(arv_camera_get_device_id(camera_.get(), e.out()));
    if (ARV_IS_GV_DEVICE(device_)) {
      // transfer none: the address belongs to the device
      GSocketAddress* addr = arv_gv_device_get_device_address(ARV_GV_DEVICE(device_));
      if (addr != nullptr && G_IS_INET_SOCKET_ADDRESS(addr)) {
        GInetAddress* inet = g_inet_socket_address_get_address(G_INET_SOCKET_ADDRESS(addr));
        gchar* text = g_inet_address_to_string(inet);
        info_.address = str_or_empty(text);
        g_free(text);
      }
    }
  }

  ~AravisDevice() override {
    stop_streaming();
    if (device_ != nullptr && lost_handler_ != 0) g_signal_handler_disconnect(device_, lost_handler_);
  }

  DeviceInfo info() const override { return info_; }

  bool has_feature(const std::string& name) override {
    GErrorHolder e;
    const gboolean ok = arv_camera_is_feature_available(camera_.get(), name.c_str(), e.out());
    if (!e.ok()) throw DeviceError("cannot query feature " + name + ": " + e.message());
    return ok != FALSE;
  }

  void set_string(const std::string& name, const std::string& value) override {
    GErrorHolder e;
    arv_camera_set_string(camera_.get(), name.c_str(), value.c_str(), e.out());
    if (!e.ok()) throw DeviceError(name + "=" + value + " rejected: " + e.message());
  }
  std::string get_string(const std::string& name) override {
    GErrorHolder e;
    const char* v = arv_camera_get_string(camera_.get(), name.c_str(), e.out());
    if (!e.ok()) throw DeviceError("cannot read " + name + ": " + e.message());
    return str_or_empty(v);
  }
  void set_integer(const std::string& name, std::int64_t value) override {
    GErrorHolder e;
    arv_camera_set_integer(camera_.get(), name.c_str(), value, e.out());
    if (!e.ok()) throw DeviceError(name + "=" + std::to_string(value) + " rejected: " + e.message());
  }
  std::int64_t get_integer(const std::string& name) override {
    GErrorHolder e;
    const gint64 v = arv_camera_get_integer(camera_.get(), name.c_str(), e.out());
    if (!e.ok()) throw DeviceError("cannot read " + name + ": " + e.message());
    return v;
  }
  void set_float(const std::string& name, double value) override {
    GErrorHolder e;
    arv_camera_set_float(camera_.get(), name.c_str(), value, e.out());
    if (!e.ok()) throw DeviceError(name + "=" + std::to_string(value) + " rejected: " + e.message());
  }
  double get_float(const std::string& name) override {
    GErrorHolder e;
    const double v = arv_camera_get_float(camera_.get(), name.c_str(), e.out());
    if (!e.ok()) throw DeviceError("cannot read " + name + ": " + e.message());
    return v;
  }
  void execute(const std::string& name) override {
    GErrorHolder e;
    arv_camera_execute_command(camera_.get(), name.c_str(), e.out());
    if (!e.ok()) throw DeviceError(name + " (command) rejected: " + e.message());
  }

  void disable_packet_size_negotiation() override {
    // Automatic negotiation can settle above the path MTU (AravisProject/aravis #1065): the configured
    // GevSCPSPacketSize is used as is.
    if (arv_camera_is_gv_device(camera_.get()))
      arv_camera_gv_set_packet_size_adjustment(camera_.get(), ARV_GV_PACKET_SIZE_ADJUSTMENT_NEVER);
  }

  void start_streaming(const StreamOptions& options) override {
    stop_streaming();
    // Read by arv_camera_create_stream: without a packet socket the stream uses a plain UDP socket (no
    // mapped receive ring, ~32 MiB less per camera, one recvmsg per packet).
    if (ARV_IS_GV_DEVICE(device_))
      arv_gv_device_set_stream_options(ARV_GV_DEVICE(device_), options.packet_socket
                                                                   ? ARV_GV_STREAM_OPTION_NONE
                                                                   : ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
    GErrorHolder e;
    const guint payload = arv_camera_get_payload(camera_.get(), e.out());
    if (!e.ok()) throw DeviceError("cannot read the payload size: " + e.message());
    stream_.reset(arv_camera_create_stream(camera_.get(), nullptr, nullptr, e.out()));
    if (!e.ok() || !stream_) throw DeviceError("cannot create the stream: " + e.message());
    // Aravis' automatic socket buffer is one payload: a few KiB for a small frame, less than the kernel's
    // per-packet overhead of one frame's datagrams, so a receiving thread that is late by one frame loses
    // packets. Ask for room for several frames (the kernel caps it at net.core.rmem_max; docs/deploy.md).
    if (ARV_IS_GV_STREAM(stream_.get()))
      g_object_set(stream_.get(), "packet-resend", ARV_GV_STREAM_PACKET_RESEND_ALWAYS, "socket-buffer",
                   ARV_GV_STREAM_SOCKET_BUFFER_FIXED, "socket-buffer-size", socket_buffer_bytes(payload), nullptr);
    for (int i = 0; i < options.buffers; ++i) arv_stream_push_buffer(stream_.get(), arv_buffer_new_allocate(payload));
    arv_camera_start_acquisition(camera_.get(), e.out());
    if (!e.ok()) {
      stream_.reset();
      throw DeviceError("AcquisitionStart rejected: " + e.message());
    }
    acquiring_ = true;
  }

  void stop_streaming() override {
    if (acquiring_) {
      GErrorHolder e;
      arv_camera_stop_acquisition(camera_.get(), e.out());  // may fail when the camera is gone; nothing to do
      acquiring_ = false;
    }
    stream_.reset();
  }

  int flush_stale_buffers() override {
    if (!stream_) return 0;
    int n = 0;
    while (ArvBuffer* b = arv_stream_try_pop_buffer(stream_.get())) {
      arv_stream_push_buffer(stream_.get(), b);
      ++n;
    }
    return n;
  }

  void software_trigger() override {
    GErrorHolder e;
    arv_camera_software_trigger(camera_.get(), e.out());
    if (!e.ok()) throw DeviceError("TriggerSoftware rejected: " + e.message());
  }

  FrameStatus wait_frame(std::int64_t timeout_ms, const std::function<void(const FrameView&)>& use) override {
    if (!stream_) throw DeviceError("stream not started");
    ArvBuffer* buffer = arv_stream_timeout_pop_buffer(stream_.get(), static_cast<guint64>(timeout_ms) * 1000u);
    if (buffer == nullptr) return FrameStatus::timeout;
    // Give the buffer back to the stream whatever `use` does.
    struct Requeue {
      ArvStream* s;
      ArvBuffer* b;
      ~Requeue() { arv_stream_push_buffer(s, b); }
    } requeue{stream_.get(), buffer};

    FrameView v;
    const ArvBufferStatus st = arv_buffer_get_status(buffer);
    v.status = st == ARV_BUFFER_STATUS_SUCCESS ? FrameStatus::success : FrameStatus::incomplete;
    v.status_name = status_name(st);
    v.frame_id = arv_buffer_get_frame_id(buffer);
    v.device_timestamp_ns = arv_buffer_get_timestamp(buffer);
    v.system_timestamp_ns = arv_buffer_get_system_timestamp(buffer);
    if (v.status == FrameStatus::success) {
      if (arv_buffer_get_payload_type(buffer) != ARV_BUFFER_PAYLOAD_TYPE_IMAGE &&
          arv_buffer_get_payload_type(buffer) != ARV_BUFFER_PAYLOAD_TYPE_EXTENDED_CHUNK_DATA) {
        v.status = FrameStatus::incomplete;
        v.status_name = "not_an_image";
      } else {
        size_t size = 0;
        v.data = arv_buffer_get_image_data(buffer, &size);
        v.size = size;
        v.width = arv_buffer_get_image_width(buffer);
        v.height = arv_buffer_get_image_height(buffer);
        v.pixel_format = format_name(arv_buffer_get_image_pixel_format(buffer));
        gint xp = 0, yp = 0;
        arv_buffer_get_image_padding(buffer, &xp, &yp);
        v.x_padding = xp;
        v.y_padding = yp;
      }
    }
    use(v);
    return v.status;
  }

  StreamStats stream_stats() override {
    StreamStats s;
    if (!stream_) return s;
    guint64 completed = 0, failures = 0, underruns = 0;
    arv_stream_get_statistics(stream_.get(), &completed, &failures, &underruns);
    s.completed = completed;
    s.failures = failures;
    s.underruns = underruns;
    if (ARV_IS_GV_STREAM(stream_.get())) {
      guint64 resent = 0, missing = 0;
      arv_gv_stream_get_statistics(ARV_GV_STREAM(stream_.get()), &resent, &missing);
      s.resent_packets = resent;
      s.missing_packets = missing;
    }
    return s;
  }

  void probe() override {
    // A raw bootstrap register read (GigE Vision "Version", address 0): GenICam features may be served
    // from Aravis' cache, a register read always goes to the device.
    GErrorHolder e;
    guint32 value = 0;
    arv_device_read_register(device_, 0x0000, &value, e.out());
    if (!e.ok()) throw DeviceError("control channel: " + e.message());
  }

  bool control_lost() const override { return lost_.load(); }
  void abandon() override { acquiring_ = false; }

 private:
  static void on_control_lost(ArvDevice*, gpointer self) {
    static_cast<AravisDevice*>(self)->lost_.store(true);  // heartbeat thread: only set a flag
  }

  GObjectPtr<ArvCamera> camera_;
  ArvDevice* device_ = nullptr;
  gulong lost_handler_ = 0;
  GObjectPtr<ArvStream> stream_;
  bool acquiring_ = false;
  std::atomic<bool> lost_{false};
  DeviceInfo info_;
};

class AravisFactory final : public DeviceFactory {
 public:
  std::unique_ptr<CameraDevice> open(const std::string& device_id) override {
    std::lock_guard<std::mutex> lock(g_open_mutex);
    std::string name = device_id;
    if (!is_ipv4(device_id)) {
      // A serial number or an address is not an Aravis device id: look it up in a fresh discovery.
      arv_update_device_list();
      const unsigned n = arv_get_n_devices();
      for (unsigned i = 0; i < n; ++i) {
        if (str_or_empty(arv_get_device_serial_nbr(i)) == device_id ||
            str_or_empty(arv_get_device_id(i)) == device_id ||
            str_or_empty(arv_get_device_physical_id(i)) == device_id) {
          name = str_or_empty(arv_get_device_id(i));
          std::string found = "device ";
          found.append(device_id).append(" found as ").append(name).append(" at ");
          found.append(str_or_empty(arv_get_device_address(i)));
          log::debug(kLog, found);
          break;
        }
      }
    }
    GErrorHolder e;
    ArvCamera* cam = arv_camera_new(name.c_str(), e.out());  // also matches a user-defined name
    if (!e.ok() || cam == nullptr) {
      if (cam != nullptr) g_object_unref(cam);
      throw DeviceError("cannot open camera " + device_id + ": " + (e.ok() ? std::string("not found") : e.message()));
    }
    // A controller that died keeps the camera's control privilege until its heartbeat times out
    // (seconds). Aravis then opens the camera in monitor mode, where settings may seem to apply but the
    // stream is refused: say so plainly and let the worker retry with backoff.
    ArvDevice* device = arv_camera_get_device(cam);
    if (ARV_IS_GV_DEVICE(device) && !arv_gv_device_is_controller(ARV_GV_DEVICE(device))) {
      GErrorHolder ce;
      const gboolean took = arv_gv_device_take_control(ARV_GV_DEVICE(device), ce.out());
      if (!took || !ce.ok()) {
        g_object_unref(cam);
        throw DeviceError("camera " + device_id + " is controlled by another application (GVCP control privilege)" +
                          (ce.ok() ? std::string() : ": " + ce.message()));
      }
    }
    return std::make_unique<AravisDevice>(cam);
  }
};

}  // namespace

std::unique_ptr<DeviceFactory> make_aravis_factory() { return std::make_unique<AravisFactory>(); }

}  // namespace fgc
