// Purpose: tells a supervisor the service is alive (docs/deploy.md): sd_notify READY=1
// once, WATCHDOG=1 on every beat and STOPPING=1 at stop when $NOTIFY_SOCKET is set, and the mtime of
// $FGC_HEARTBEAT_FILE refreshed on every beat (read by `python -m fgc_common.health <file>`).
#pragma once

#include <string>

namespace fgc {

class Liveness {
 public:
  Liveness(std::string heartbeat_file, bool notify_systemd);
  // From $FGC_HEARTBEAT_FILE and $NOTIFY_SOCKET (read once, at start).
  static Liveness from_environment();

  // The caller has just proved the service alive and connected: READY=1 the first time, WATCHDOG=1
  // after, and the heartbeat file touched. Failures are logged once, never fatal.
  void beat();
  void stopping();  // STOPPING=1
  bool ready() const { return ready_; }

 private:
  void notify(const char* state) const;
  std::string heartbeat_file_;
  bool notify_systemd_;
  bool ready_ = false;
  bool heartbeat_failed_ = false;
};

}  // namespace fgc
