#include "service.hpp"

#include <glib.h>
#include <unistd.h>

#include <chrono>

#include "log.hpp"
#include "spool.hpp"

namespace fgc {
namespace {
constexpr const char* kLog = "service";
constexpr std::size_t kMaxLoggedInput = 1024;
constexpr std::size_t kRememberedCaptureIds = 4096;

std::string hostname() {
  char buf[256] = {0};
  if (::gethostname(buf, sizeof buf - 1) != 0) return "";
  return buf;
}
}  // namespace

Service::Service(Config cfg, std::unique_ptr<DeviceFactory> factory)
    : cfg_(std::move(cfg)),
      trigger_topic_(topic_of(event::kCameraTrigger, cfg_.rig.name)),
      schemas_(cfg_.camera_service.schema_dir),
      envelopes_(source_of(cfg_.rig.name)),
      factory_(std::move(factory)) {
  for (const auto* k :
       {&event::kServiceStatus, &event::kCameraStatus, &event::kCameraFrame, &event::kError, &event::kCameraTrigger})
    if (!schemas_.has_type(k->type))
      throw SchemaError(std::string("no schema for ") + k->type + " in " + cfg_.camera_service.schema_dir + "/events");
  const int leftovers = prepare_spool_dir(cfg_.camera_service.spool_dir);
  if (leftovers > 0)
    log::info(kLog, "removed " + std::to_string(leftovers) + " temporary spool file(s) a previous run left behind");
  quota_ = std::make_unique<SpoolQuota>(cfg_.camera_service.spool_dir, cfg_.camera_service.spool_max_bytes);
  const std::string canonical = config_to_json(cfg_).dump();
  gchar* sum = g_compute_checksum_for_string(G_CHECKSUM_SHA256, canonical.c_str(), -1);
  config_digest_ = std::string("sha256:") + sum;
  g_free(sum);
  started_at_ = format_time_ms(now_unix_ms());

  std::vector<CaptureTarget*> targets;
  for (const auto& c : cfg_.camera_service.cameras) {
    workers_.push_back(std::make_unique<CameraWorker>(
        c, *factory_, cfg_.camera_service.spool_dir, *this, Backoff{}, quota_.get(),
        StreamOptions{static_cast<int>(cfg_.camera_service.stream_buffers), cfg_.camera_service.packet_socket}));
    targets.push_back(workers_.back().get());
  }
  // Capture ids taken survive a restart (a replayed trigger must not overwrite an image): a small file,
  // hidden so that spool readers skip it.
  orchestrator_ = std::make_unique<TriggerOrchestrator>(targets, *this, kRememberedCaptureIds,
                                                        cfg_.camera_service.spool_dir + "/.capture-ids");

  BusOptions bo;
  bo.host = cfg_.broker.host;
  bo.port = static_cast<int>(cfg_.broker.port);
  bo.keepalive_s = static_cast<int>(cfg_.broker.keepalive_s);
  bo.username = cfg_.broker.username;
  bo.password = cfg_.broker.password;
  bo.tls_ca = cfg_.broker.tls_ca;
  bo.tls_cert = cfg_.broker.tls_cert;
  bo.tls_key = cfg_.broker.tls_key;
  bo.client_id = "fgc-" + cfg_.rig.name + "-" + kServiceName;
  bo.will_topic = topic_of(event::kServiceStatus, cfg_.rig.name, {"", kServiceName});
  bo.will_kind = &event::kServiceStatus;
  bo.will_payload = envelopes_.make_last_will(event::kServiceStatus, service_status("offline", "last will")).dump();
  bus_ = std::make_unique<MqttBus>(bo);
  bus_->subscribe(event::kCameraTrigger, trigger_topic_);
  bus_->on_connect([this] { on_connect(); });
  bus_->on_message([this](const std::string& t, const void* p, std::size_t n, bool r) { on_message(t, p, n, r); });
}

Service::~Service() {
  try {
    stop();                            // (main stops it first, with the budget; this is for tests and error paths)
  } catch (const std::exception& e) {  // a destructor must not throw; stop() publishes and joins
    log::error(kLog, std::string("stop during destruction failed: ") + e.what());
  }
}

nlohmann::ordered_json Service::service_status(const std::string& state, const std::string& reason) const {
  nlohmann::ordered_json d;
  d["service"] = kServiceName;
  d["state"] = state;
  d["version"] = kServiceVersion;
  d["config_digest"] = config_digest_;
  d["pid"] = static_cast<std::int64_t>(::getpid());
  d["host"] = truncate_utf8(hostname(), 255);
  d["started_at"] = started_at_;
  if (!reason.empty()) d["reason"] = reason;
  return d;
}

void Service::start() {
  if (started_) return;
  started_ = true;
  log::info(kLog,
            "starting: rig " + cfg_.rig.name + ", " + std::to_string(workers_.size()) + " camera(s), spool " +
                cfg_.camera_service.spool_dir + ", broker " + cfg_.broker.host + ":" + std::to_string(cfg_.broker.port),
            {{"user", cfg_.broker.username},
             {"password_from", cfg_.broker_password_source.empty() ? "none" : cfg_.broker_password_source},
             {"tls", cfg_.broker.tls_ca.empty() ? "off" : "ca " + cfg_.broker.tls_ca}});
  bus_->start();
  for (auto& w : workers_) w->start();
  housekeeping_ = std::thread([this] { housekeeping(); });
}

bool Service::stop(int budget_ms) {
  if (!started_) return true;
  started_ = false;
  const auto t0 = std::chrono::steady_clock::now();
  {
    std::lock_guard<std::mutex> lock(hk_mutex_);  // no lost wake-up of the housekeeping wait
    stopping_ = true;
  }
  hk_cv_.notify_all();
  if (housekeeping_.joinable()) housekeeping_.join();
  // Every worker is asked first, so cameras that are gone time out in parallel, and all within one budget.
  for (auto& w : workers_) w->request_stop();
  const auto deadline = t0 + std::chrono::milliseconds(budget_ms);
  bool all_released = true;
  for (auto& w : workers_) all_released = w->stop_within(deadline) && all_released;
  if (bus_->connected()) {
    for (auto& w : workers_) {
      auto st = w->status_data();
      st["online"] = false;  // also for a camera whose thread was left behind
      st["reason"] = "service stopped";
      publish(event::kCameraStatus, {w->label(), ""}, st, 1000);
    }
    publish(event::kServiceStatus, {"", kServiceName}, service_status("offline", "clean shutdown"), 2000);
  }
  bus_->stop();
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0).count();
  log::info(kLog, all_released ? "stopped" : "stopped, leaving camera threads behind",
            {{"stop_ms", std::to_string(ms)}});
  return all_released;
}

bool Service::healthy() const {
  const auto now =
      std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
          .count();
  // the housekeeping loop ticks every 2 s, the network loop every 200 ms
  return started_ && bus_->alive(5000) && now - housekeeping_tick_ms_.load() <= 5000;
}

void Service::housekeeping() {
  // Stats change with every frame; the retained status is refreshed at most every 2 s.
  std::unique_lock<std::mutex> lock(hk_mutex_);
  while (!stopping_) {
    housekeeping_tick_ms_ =
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
            .count();
    hk_cv_.wait_for(lock, std::chrono::seconds(2), [&] { return stopping_.load(); });
    if (stopping_) break;
    // Space may come back while nothing is triggered (the scheduler pauses on spool_full): look again.
    quota_->recheck();
    const bool full = quota_->full();
    const bool changed = full != spool_full_published_;
    if (changed) {
      log::warning(kLog, full ? "spool full: frames are refused until space returns" : "spool has room again");
      spool_full_published_ = full;
    }
    for (auto& w : workers_)
      if (w->take_dirty() || changed) camera_status(w->label(), w->status_data());
  }
}

void Service::on_connect() {
  publish(event::kServiceStatus, {"", kServiceName}, service_status("online", ""));
  for (auto& w : workers_) camera_status(w->label(), w->status_data());
}

void Service::on_message(const std::string& topic, const void* payload, std::size_t size, bool retained) {
  if (topic != trigger_topic_) return;
  const InboundResult r =
      parse_trigger_message(payload, size, schemas_, {now_unix_ms(), cfg_.camera_service.trigger_max_age_ms, retained});
  if (r.rejection) {
    const std::size_t shown = std::min(size, kMaxLoggedInput * 4);
    const std::string input(static_cast<const char*>(payload), payload != nullptr ? shown : 0);
    log::warning(kLog, "rejected message on " + topic + ": " + r.rejection->code + ": " + r.rejection->message);
    error(error_data(r.rejection->code, r.rejection->message, topic, input, static_cast<std::int64_t>(size)));
    return;
  }
  orchestrator_->handle(*r.trigger);
}

void Service::publish(const registry::EventKind& kind, const TopicParams& params, nlohmann::ordered_json data,
                      int wait_ms) {
  const std::string topic = topic_of(kind, cfg_.rig.name, params);
  // Offline, the message could not leave: do not spend a sequence number on it (the recorder would
  // report a gap). Statuses are re-sent on connect; a frame stays in the spool, where the
  // encoder-worker's rescan finds it.
  if (!bus_->connected()) {
    log::warning(kLog, std::string("broker offline: not publishing ") + kind.type + " on " + topic);
    return;
  }
  const std::string text =
      envelopes_.make(kind, std::move(data)).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  // A message that fails its own schema is a bug here: say so loudly, still publish (dropping a frame
  // event would lose a capture).
  const std::string err = schemas_.validate_message(text);
  if (!err.empty()) log::error(kLog, std::string("outgoing ") + kind.type + " does not validate: " + err);
  bus_->publish(kind, topic, text, wait_ms);
}

void Service::frame(const std::string& label, const nlohmann::ordered_json& data) {
  publish(event::kCameraFrame, {label, ""}, data);
}

void Service::error(const nlohmann::ordered_json& data) { publish(event::kError, {}, data); }

void Service::camera_status(const std::string& label, const nlohmann::ordered_json& data) {
  publish(event::kCameraStatus, {label, ""}, data);
}

}  // namespace fgc
