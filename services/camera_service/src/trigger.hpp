// Purpose: trigger orchestration: drop capture ids already taken (bounded memory), resolve the target
// cameras, and hand the capture to every target's worker at once (they run in parallel).
#pragma once

#include <cstddef>
#include <deque>
#include <mutex>
#include <string>
#include <unordered_set>
#include <vector>

#include "event_sink.hpp"
#include "inbound.hpp"

namespace fgc {

// What the orchestrator needs from a camera (CameraWorker in the service, a stub in tests).
class CaptureTarget {
 public:
  virtual ~CaptureTarget() = default;
  virtual const std::string& target_label() const = 0;
  virtual bool target_online() const = 0;
  virtual bool target_submit(const Trigger& t, std::string* why) = 0;
};

// The most recent `capacity` ids; older ones are forgotten first. With a path, they survive a restart:
// loaded at construction, each new id appended (and flushed) before it is acted on, the file rewritten
// when it holds twice the capacity, so it stays bounded.
class RecentIds {
 public:
  explicit RecentIds(std::size_t capacity, std::string path = "");
  bool insert(const std::string& id);  // false if already present
  std::size_t size() const { return order_.size(); }

 private:
  void remember(const std::string& id);
  void append(const std::string& id);
  void rewrite();
  std::size_t capacity_;
  std::string path_;
  std::size_t lines_in_file_ = 0;
  std::deque<std::string> order_;
  std::unordered_set<std::string> set_;
};

class TriggerOrchestrator {
 public:
  TriggerOrchestrator(std::vector<CaptureTarget*> targets, EventSink& sink, std::size_t remember = 4096,
                      std::string ids_path = "")
      : targets_(std::move(targets)), sink_(sink), recent_(remember, std::move(ids_path)) {}

  // Returns the number of cameras the capture was handed to (0 for a duplicate).
  int handle(const Trigger& t);

 private:
  std::vector<CaptureTarget*> targets_;
  EventSink& sink_;
  std::mutex mutex_;
  RecentIds recent_;
};

}  // namespace fgc
