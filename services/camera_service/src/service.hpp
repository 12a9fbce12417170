// Purpose: wires the camera-service together: config -> schemas -> workers -> orchestrator -> bus;
// publishes (and validates) every outgoing event and validates every incoming one.
#pragma once

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "bus.hpp"
#include "camera_worker.hpp"
#include "config.hpp"
#include "events.hpp"
#include "schema_registry.hpp"
#include "spool.hpp"
#include "trigger.hpp"

namespace fgc {

class Service final : public EventSink {
 public:
  Service(Config cfg, std::unique_ptr<DeviceFactory> factory);
  ~Service() override;

  void start();
  // Publishes offline statuses, then disconnects cleanly; bounded: cameras that do not let go within
  // budget_ms are left behind. Returns false then (the process must exit without destroying this).
  bool stop(int budget_ms = 4000);
  // Connected to the broker and every loop of the service went round recently (for the watchdog).
  bool healthy() const;

  // EventSink
  void frame(const std::string& label, const nlohmann::ordered_json& data) override;
  void error(const nlohmann::ordered_json& data) override;
  void camera_status(const std::string& label, const nlohmann::ordered_json& data) override;

 private:
  void on_connect();
  void on_message(const std::string& topic, const void* payload, std::size_t size, bool retained);
  // The only publish: topic, QoS and retain come from the registry's kind.
  void publish(const registry::EventKind& kind, const TopicParams& params, nlohmann::ordered_json data,
               int wait_ms = 0);
  nlohmann::ordered_json service_status(const std::string& state, const std::string& reason) const;
  void housekeeping();

  Config cfg_;
  std::string trigger_topic_;
  SchemaRegistry schemas_;
  EnvelopeFactory envelopes_;
  std::unique_ptr<DeviceFactory> factory_;
  std::unique_ptr<SpoolQuota> quota_;
  bool spool_full_published_ = false;  // housekeeping thread only
  std::vector<std::unique_ptr<CameraWorker>> workers_;
  std::unique_ptr<TriggerOrchestrator> orchestrator_;
  std::unique_ptr<MqttBus> bus_;
  std::string config_digest_;
  std::string started_at_;
  std::thread housekeeping_;
  std::mutex hk_mutex_;
  std::condition_variable hk_cv_;
  std::atomic<bool> stopping_{false};
  std::atomic<std::int64_t> housekeeping_tick_ms_{0};  // steady clock
  bool started_ = false;
};

}  // namespace fgc
