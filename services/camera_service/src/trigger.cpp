#include "trigger.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>

#include "events.hpp"
#include "labels.hpp"
#include "log.hpp"

namespace fgc {
namespace {
constexpr const char* kLog = "trigger";
}

RecentIds::RecentIds(std::size_t capacity, std::string path) : capacity_(capacity), path_(std::move(path)) {
  if (path_.empty()) return;
  std::ifstream in(path_);
  std::string line;
  while (std::getline(in, line)) {
    ++lines_in_file_;
    if (is_valid_capture_id(line) && set_.count(line) == 0) remember(line);  // a torn last line is skipped
  }
  if (!order_.empty()) log::info(kLog, "remembering " + std::to_string(order_.size()) + " capture ids from " + path_);
}

void RecentIds::remember(const std::string& id) {
  order_.push_back(id);
  set_.insert(id);
  while (order_.size() > capacity_) {
    set_.erase(order_.front());
    order_.pop_front();
  }
}

void RecentIds::append(const std::string& id) {
  if (path_.empty()) return;
  if (lines_in_file_ >= 2 * capacity_) {
    rewrite();
    return;
  }
  const int fd = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  const std::string line = id + "\n";
  const bool ok =
      fd >= 0 && ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size()) && ::fdatasync(fd) == 0;
  if (fd >= 0) ::close(fd);
  if (!ok) log::error(kLog, "cannot append to " + path_ + ": a restart may forget capture " + id);
  ++lines_in_file_;
}

void RecentIds::rewrite() {
  // temp + rename: a crash leaves the old file or the new one, never half of one
  const std::string tmp = path_ + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    for (const auto& id : order_) out << id << '\n';
    if (!out) {
      log::error(kLog, "cannot rewrite " + tmp);
      return;
    }
  }
  if (std::rename(tmp.c_str(), path_.c_str()) != 0) log::error(kLog, "cannot rename " + tmp + " to " + path_);
  lines_in_file_ = order_.size();
}

bool RecentIds::insert(const std::string& id) {
  if (set_.count(id) != 0) return false;
  remember(id);
  append(id);  // before the capture is handed on: a crash right after never lets the id repeat
  return true;
}

int TriggerOrchestrator::handle(const Trigger& t) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!recent_.insert(t.capture_id)) {
      log::warning(kLog, "capture " + t.capture_id + " already taken; trigger refused", {{"capture_id", t.capture_id}});
      sink_.error(
          error_data(error_code::kCameraDuplicateCapture,
                     "capture id " + t.capture_id + " was already taken; refused so that no image is overwritten", "",
                     "", -1, t.capture_id));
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
