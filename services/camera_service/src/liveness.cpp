#include "liveness.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <string>
#include <system_error>

#include "log.hpp"

namespace fgc {
namespace {
constexpr const char* kLog = "liveness";
}

Liveness::Liveness(std::string heartbeat_file, bool notify_systemd)
    : heartbeat_file_(std::move(heartbeat_file)), notify_systemd_(notify_systemd) {}

Liveness Liveness::from_environment() {
  // Read once in main, before any thread exists.
  const char* file = std::getenv("FGC_HEARTBEAT_FILE");  // NOLINT(concurrency-mt-unsafe)
  const char* sock = std::getenv("NOTIFY_SOCKET");       // NOLINT(concurrency-mt-unsafe)
  return Liveness(file != nullptr ? file : "", sock != nullptr && *sock != '\0');
}

void Liveness::notify(const char* state) const {
  if (!notify_systemd_) return;
  const int rc = sd_notify(0, state);
  if (rc < 0)
    log::warning(kLog, std::string("sd_notify ") + state + " failed: " + std::generic_category().message(-rc));
}

void Liveness::beat() {
  // The file first: a supervisor told READY=1 may look at it at once.
  if (!heartbeat_file_.empty()) {
    // Create if missing, then set the mtime to now: the health check reads only the mtime.
    const int fd = ::open(heartbeat_file_.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
    const bool ok = fd >= 0 && ::futimens(fd, nullptr) == 0;
    const int err = errno;
    if (fd >= 0) ::close(fd);
    if (!ok && !heartbeat_failed_)
      log::warning(kLog,
                   "cannot touch the heartbeat file " + heartbeat_file_ + ": " + std::generic_category().message(err));
    heartbeat_failed_ = !ok;
  }
  if (!ready_) {
    notify("READY=1");
    ready_ = true;
    log::info(kLog, "ready: broker connected, main loop alive");
  } else {
    notify("WATCHDOG=1");
  }
}

void Liveness::stopping() { notify("STOPPING=1"); }

}  // namespace fgc
