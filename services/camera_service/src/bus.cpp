#include "bus.hpp"

#include <mosquitto.h>
#include <mqtt_protocol.h>

#include <chrono>
#include <stdexcept>

#include "log.hpp"

namespace fgc {
namespace {
constexpr const char* kLog = "bus";

struct LibInit {
  LibInit() { mosquitto_lib_init(); }
  ~LibInit() { mosquitto_lib_cleanup(); }
};
void ensure_lib() { static LibInit init; }
std::int64_t steady_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

MqttBus::MqttBus(BusOptions options) : options_(std::move(options)) {
  ensure_lib();
  // clean start: the camera-service keeps no state a missed trigger could recover (the scheduler times out).
  mosq_ = mosquitto_new(options_.client_id.c_str(), true, this);
  if (mosq_ == nullptr) throw std::runtime_error("mosquitto_new failed");
  mosquitto_int_option(mosq_, MOSQ_OPT_PROTOCOL_VERSION, MQTT_PROTOCOL_V5);
  mosquitto_threaded_set(mosq_, true);  // publish() is called from worker threads
  mosquitto_connect_v5_callback_set(mosq_, &MqttBus::handle_connect);
  mosquitto_disconnect_v5_callback_set(mosq_, &MqttBus::handle_disconnect);
  mosquitto_message_v5_callback_set(mosq_, &MqttBus::handle_message);
  mosquitto_publish_v5_callback_set(mosq_, &MqttBus::handle_publish);
  mosquitto_log_callback_set(mosq_, &MqttBus::handle_log);  // TLS failures are explained only there
  if (!options_.username.empty()) {
    const int rc = mosquitto_username_pw_set(mosq_, options_.username.c_str(),
                                             options_.password.empty() ? nullptr : options_.password.c_str());
    if (rc != MOSQ_ERR_SUCCESS)
      throw std::runtime_error(std::string("mosquitto_username_pw_set: ") + mosquitto_strerror(rc));
  }
  if (!options_.tls_ca.empty()) {
    const auto opt = [](const std::string& s) { return s.empty() ? nullptr : s.c_str(); };
    int rc = mosquitto_tls_set(mosq_, options_.tls_ca.c_str(), nullptr, opt(options_.tls_cert), opt(options_.tls_key),
                               nullptr);
    if (rc != MOSQ_ERR_SUCCESS) throw std::runtime_error(std::string("mosquitto_tls_set: ") + mosquitto_strerror(rc));
    // Verify the broker's certificate (and its host name: libmosquitto checks it unless told not to).
    rc = mosquitto_tls_opts_set(mosq_, 1, nullptr, nullptr);
    if (rc != MOSQ_ERR_SUCCESS)
      throw std::runtime_error(std::string("mosquitto_tls_opts_set: ") + mosquitto_strerror(rc));
  }
  if (!options_.will_topic.empty() && options_.will_kind != nullptr) {
    const int rc = mosquitto_will_set_v5(mosq_, options_.will_topic.c_str(),
                                         static_cast<int>(options_.will_payload.size()), options_.will_payload.data(),
                                         options_.will_kind->qos, options_.will_kind->retain, nullptr);
    if (rc != MOSQ_ERR_SUCCESS) throw std::runtime_error(std::string("mosquitto_will_set: ") + mosquitto_strerror(rc));
  }
}

MqttBus::~MqttBus() {
  stop();
  if (mosq_ != nullptr) mosquitto_destroy(mosq_);
}

std::size_t MqttBus::pending() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return pending_.size();
}

bool MqttBus::alive(std::int64_t max_age_ms) const {
  return connected_.load() && steady_ms() - last_loop_ms_.load() <= max_age_ms;
}

void MqttBus::subscribe(const registry::EventKind& kind, const std::string& topic) {
  std::lock_guard<std::mutex> lock(mutex_);
  subscriptions_.emplace_back(topic, kind.qos);
}

void MqttBus::start() {
  if (started_) return;
  started_ = true;
  stopping_ = false;
  // Our own network thread rather than mosquitto_loop_start(): libmosquitto's loop gives up when the
  // very first connect fails (broker not up yet), and on some errors; this one never does.
  thread_ = std::thread([this] { run(); });
}

void MqttBus::sleep_unless_stopped(int ms) {
  std::unique_lock<std::mutex> lock(mutex_);
  acked_cv_.wait_for(lock, std::chrono::milliseconds(ms), [&] { return stopping_.load(); });
}

void MqttBus::run() {
  int delay_ms = 1000;
  std::string last_error;
  while (!stopping_) {
    int rc = mosquitto_connect(mosq_, options_.host.c_str(), options_.port, options_.keepalive_s);
    if (rc == MOSQ_ERR_SUCCESS) {
      last_error.clear();
      // The socket is open; handle_connect() runs when the CONNACK arrives.
      const auto stop_deadline_unset = std::chrono::steady_clock::time_point::max();
      auto stop_deadline = stop_deadline_unset;
      while (true) {
        rc = mosquitto_loop(mosq_, 200, 1);
        last_loop_ms_ = steady_ms();
        if (rc != MOSQ_ERR_SUCCESS) break;
        if (stopping_) {  // give the DISCONNECT a moment to leave, then go
          if (stop_deadline == stop_deadline_unset)
            stop_deadline = std::chrono::steady_clock::now() + std::chrono::seconds(1);
          else if (std::chrono::steady_clock::now() > stop_deadline)
            break;
        }
      }
      const bool was_connected = connected_.exchange(false);
      if (stopping_) break;
      if (was_connected) delay_ms = 1000;
      log::warning(kLog, std::string("connection to the broker lost (") + mosquitto_strerror(rc) + "), reconnecting");
    } else {
      const std::string err = mosquitto_strerror(rc);
      if (err != last_error)
        log::warning(kLog, "cannot connect to " + options_.host + ":" + std::to_string(options_.port) + " (" + err +
                               "), retrying every " + std::to_string(delay_ms / 1000) + "-10 s");
      last_error = err;
    }
    sleep_unless_stopped(delay_ms);
    delay_ms = std::min(delay_ms * 2, 10000);
  }
  mosquitto_disconnect(mosq_);  // closes the socket if still open (no-op otherwise)
}

bool MqttBus::publish(const registry::EventKind& kind, const std::string& topic, const std::string& payload,
                      int wait_ms) {
  const int qos = kind.qos;
  const bool retain = kind.retain;
  const bool wait = wait_ms > 0 && qos > 0;
  int mid = 0;
  // Register the mid before the PUBACK can be handled (handle_publish takes the same lock).
  std::unique_lock<std::mutex> lock(mutex_);
  if (qos > 0 && pending_.size() >= kMaxPending) {
    if (refused_full_++ % 100 == 0)  // the first of a run, then every 100th: the log must not flood either
      log::error(kLog,
                 "outgoing queue full (" + std::to_string(kMaxPending) + " unacknowledged): refused " +
                     std::to_string(refused_full_) + " publish(es) so far",
                 {{"topic", topic}});
    return false;
  }
  const int rc = mosquitto_publish_v5(mosq_, &mid, topic.c_str(), static_cast<int>(payload.size()), payload.data(), qos,
                                      retain, nullptr);
  if (rc != MOSQ_ERR_SUCCESS) {
    lock.unlock();
    log::warning(kLog, "publish to " + topic + " failed: " + mosquitto_strerror(rc));
    return false;
  }
  if (qos > 0) pending_.insert(mid);
  if (!wait) return true;
  waiting_.insert(mid);
  const bool ok = acked_cv_.wait_for(lock, std::chrono::milliseconds(wait_ms), [&] { return acked_.count(mid) != 0; });
  waiting_.erase(mid);
  acked_.erase(mid);
  return ok;
}

void MqttBus::stop() {
  if (!started_) return;
  started_ = false;
  // A normal DISCONNECT: the broker then does not publish the will.
  mosquitto_disconnect_v5(mosq_, MQTT_RC_NORMAL_DISCONNECTION, nullptr);
  {
    std::lock_guard<std::mutex> lock(mutex_);  // the run loop's backoff sleep waits on this lock/cv
    stopping_ = true;
  }
  acked_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  connected_ = false;
}

void MqttBus::handle_connect(mosquitto* m, void* self_ptr, int rc, int, const mosquitto_property*) {
  auto* self = static_cast<MqttBus*>(self_ptr);
  if (rc != 0) {  // refused (CONNACK reason code): not connected; the network thread retries with backoff
    const std::string who = self->options_.username.empty() ? "anonymously" : "as user " + self->options_.username;
    std::string hint;
    if (rc == MQTT_RC_BAD_USERNAME_OR_PASSWORD || rc == MQTT_RC_NOT_AUTHORIZED)
      hint = " (check [broker] username, password_file / credentials_dir against the broker's password file)";
    log::error(kLog,
               "broker " + self->options_.host + ":" + std::to_string(self->options_.port) +
                   " refused the connection " + who + ": " + mosquitto_reason_string(rc) + hint,
               {{"reason_code", std::to_string(rc)}});
    return;
  }
  {
    // clean start: what the old session had in flight is gone (or re-sent and acknowledged anew)
    std::lock_guard<std::mutex> lock(self->mutex_);
    self->pending_.clear();
  }
  self->connected_ = true;
  log::info(kLog,
            "connected to " + self->options_.host + ":" + std::to_string(self->options_.port) +
                (self->options_.tls_ca.empty() ? "" : " (TLS)") + " as " + self->options_.client_id,
            {{"user", self->options_.username}});
  std::vector<std::pair<std::string, int>> subs;
  {
    std::lock_guard<std::mutex> lock(self->mutex_);
    subs = self->subscriptions_;
  }
  for (const auto& [topic, qos] : subs) {
    const int src = mosquitto_subscribe_v5(m, nullptr, topic.c_str(), qos, 0, nullptr);
    if (src != MOSQ_ERR_SUCCESS) log::error(kLog, "subscribe " + topic + " failed: " + mosquitto_strerror(src));
  }
  if (self->connect_handler_) self->connect_handler_();
}

void MqttBus::handle_disconnect(mosquitto*, void* self_ptr, int rc, const mosquitto_property*) {
  auto* self = static_cast<MqttBus*>(self_ptr);
  self->connected_ = false;
  if (rc != 0) log::debug(kLog, "disconnected, reason " + std::to_string(rc));
}

void MqttBus::handle_message(mosquitto*, void* self_ptr, const mosquitto_message* msg, const mosquitto_property*) {
  auto* self = static_cast<MqttBus*>(self_ptr);
  if (!self->message_handler_ || msg == nullptr || msg->topic == nullptr) return;
  try {
    self->message_handler_(msg->topic, msg->payload, static_cast<std::size_t>(msg->payloadlen), msg->retain);
  } catch (const std::exception& e) {  // a handler bug must not take the network thread down
    log::error(kLog, std::string("message handler failed: ") + e.what());
  }
}

void MqttBus::handle_log(mosquitto*, void*, int level, const char* text) {
  // libmosquitto's own messages: only errors matter here (e.g. "OpenSSL Error ... certificate verify failed").
  if ((level & MOSQ_LOG_ERR) != 0 && text != nullptr) log::error(kLog, std::string("libmosquitto: ") + text);
}

void MqttBus::handle_publish(mosquitto*, void* self_ptr, int mid, int, const mosquitto_property*) {
  auto* self = static_cast<MqttBus*>(self_ptr);
  {
    std::lock_guard<std::mutex> lock(self->mutex_);
    self->pending_.erase(mid);
    if (self->waiting_.count(mid) == 0) return;  // nobody waits for this one
    self->acked_.insert(mid);
  }
  self->acked_cv_.notify_all();
}

}  // namespace fgc
