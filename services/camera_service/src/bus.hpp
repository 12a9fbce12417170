// Purpose: the only module that talks to the broker (libmosquitto, MQTT v5): connect with a retained
// last will, reconnect by itself (also when the very first connect fails), renew subscriptions on
// every connect; QoS and retain of every publish and subscription come from the registry's event kind.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <mosquitto.h>

#include "generated/registry.hpp"

namespace fgc {

struct BusOptions {
  std::string host = "127.0.0.1";
  int port = 1883;
  int keepalive_s = 30;
  std::string client_id;
  std::string username;  // "" = anonymous
  std::string password;  // "" = none
  std::string tls_ca;    // non-empty: TLS, the broker's certificate verified against this CA
  std::string tls_cert;  // optional client certificate and key
  std::string tls_key;
  std::string will_topic;
  std::string will_payload;
  const registry::EventKind* will_kind = nullptr;  // QoS and retain of the will
};

class MqttBus {
 public:
  using MessageHandler =
      std::function<void(const std::string& topic, const void* payload, std::size_t size, bool retained)>;
  // Unacknowledged QoS 1 publishes held at most (libmosquitto's own queue has no bound): past it a
  // publish is refused and counted (a frame event refused stays in the spool, where the encoder's
  // rescan finds it; statuses are re-sent).
  static constexpr std::size_t kMaxPending = 1000;
  using ConnectHandler = std::function<void()>;

  explicit MqttBus(BusOptions options);
  ~MqttBus();
  MqttBus(const MqttBus&) = delete;
  MqttBus& operator=(const MqttBus&) = delete;

  // Handlers run on the network thread; set them before start().
  void on_message(MessageHandler h) { message_handler_ = std::move(h); }
  void on_connect(ConnectHandler h) { connect_handler_ = std::move(h); }
  // Remembered and (re)subscribed on every connect, at the kind's QoS.
  void subscribe(const registry::EventKind& kind, const std::string& topic);

  void start();  // non-blocking: connects in the background and keeps reconnecting
  // Publishes at the kind's QoS and retain flag and waits up to wait_ms for the broker's PUBACK
  // (0 = don't wait). Returns false if not sent (or not acknowledged in time).
  bool publish(const registry::EventKind& kind, const std::string& topic, const std::string& payload, int wait_ms = 0);
  void stop();  // clean DISCONNECT (the broker then does not publish the will)
  bool connected() const { return connected_.load(); }
  std::size_t pending() const;
  // Connected, and the network thread went round its loop within max_age_ms (it is not stuck).
  bool alive(std::int64_t max_age_ms) const;

 private:
  void run();  // the network thread: connect, loop, reconnect with backoff (1 s doubling to 10 s)
  void sleep_unless_stopped(int ms);

  static void handle_connect(mosquitto*, void* self, int rc, int flags, const mosquitto_property*);
  static void handle_disconnect(mosquitto*, void* self, int rc, const mosquitto_property*);
  static void handle_message(mosquitto*, void* self, const mosquitto_message* msg, const mosquitto_property*);
  static void handle_publish(mosquitto*, void* self, int mid, int reason, const mosquitto_property*);
  static void handle_log(mosquitto*, void* self, int level, const char* text);

  BusOptions options_;
  mosquitto* mosq_ = nullptr;
  MessageHandler message_handler_;
  ConnectHandler connect_handler_;
  mutable std::mutex mutex_;
  std::condition_variable acked_cv_;
  std::set<int> waiting_;  // mids a publish() call waits for
  std::set<int> acked_;
  std::set<int> pending_;           // every unacknowledged QoS 1 mid (the outgoing queue, bounded)
  std::uint64_t refused_full_ = 0;  // publishes refused because pending_ was full
  std::vector<std::pair<std::string, int>> subscriptions_;  // topic, QoS
  std::atomic<bool> connected_{false};
  std::atomic<bool> stopping_{false};
  std::atomic<std::int64_t> last_loop_ms_{0};  // steady clock, ms
  std::thread thread_;
  bool started_ = false;
};

}  // namespace fgc
