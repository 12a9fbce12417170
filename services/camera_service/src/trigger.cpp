// Purpose: implementation of duplicate suppression and trigger fan-out.
#include "trigger.hpp"

#include <algorithm>

#include "events.hpp"
#include "log.hpp"

namespace fgc {
namespace {
constexpr const char* kLog = "trigger";
}

bool RecentIds::insert(const std::string& id) {
  if (set_.count(id) != 0) return false;
  order_.push_back(id);
  set_.insert(id);
  while (order_.size() > capacity_) {
    set_.erase(order_.front());
    order_.pop_front();
  }
  return true;
}

int TriggerOrchestrator::handle(const Trigger& t) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!recent_.insert(t.capture_id)) {
      log::info(kLog, "capture " + t.capture_id + " already taken; trigger ignored");
      return 0;
    }
  }
  std::vector<CaptureTarget*> chosen;
  if (t.labels.empty()) {
    for (auto* c : targets_)
      if (c->target_online()) chosen.push_back(c);
    if (chosen.empty()) {
      sink_.error(error_data(error_code::kCameraNoneOnline, "no camera is online for capture " + t.capture_id, "", "",
                             -1, t.capture_id));
      return 0;
    }
  } else {
    for (const auto& label : t.labels) {
      auto it =
          std::find_if(targets_.begin(), targets_.end(), [&](CaptureTarget* c) { return c->target_label() == label; });
      if (it == targets_.end()) {
        sink_.error(
            error_data(error_code::kCameraUnknownLabel, "no camera is labelled " + label, "", "", -1, t.capture_id));
        continue;
      }
      if (std::find(chosen.begin(), chosen.end(), *it) == chosen.end()) chosen.push_back(*it);
    }
  }
  int n = 0;
  for (auto* c : chosen) {
    std::string why;
    if (c->target_submit(t, &why))
      ++n;
    else
      sink_.error(error_data(c->target_online() ? error_code::kCameraBusy : error_code::kCameraOffline, why, "", "", -1,
                             t.capture_id));
  }
  log::debug(kLog, "capture " + t.capture_id + " handed to " + std::to_string(n) + " camera(s)");
  return n;
}

}  // namespace fgc
