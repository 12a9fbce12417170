// Purpose: entry point of fgc-camera-service: arguments, config, the main loop that proves the service
// alive to its supervisor, and the exit codes (0 orderly stop, 2 config error, 1 fatal; docs/camera-service.md).
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>

#include "config.hpp"
#include "device.hpp"
#include "liveness.hpp"
#include "log.hpp"
#include "schema_registry.hpp"
#include "service.hpp"
#include "spool.hpp"

namespace {
constexpr int kExitStopped = 0;
constexpr int kExitFatal = 1;
constexpr int kExitConfig = 2;
constexpr int kBeatEveryS = 2;       // WATCHDOG=1 and the heartbeat file, well inside the supervisor's 5 s watchdog
constexpr int kStopBudgetMs = 4000;  // cameras that do not let go by then are left behind

void usage() {
  std::fprintf(stderr,
               "usage: fgc-camera-service [--config PATH] [--check-config]\n"
               "  PATH defaults to $FGC_CONFIG, then config/sim.toml (relative to the working directory).\n"
               "  --check-config: validate the file (schemas/config, then the service's own checks), print\n"
               "                  every problem naming table and key, exit 0 (valid) or 2; touches nothing else\n"
               "exit status: 0 after SIGTERM/SIGINT, 2 for a configuration error, 1 for any other fatal error\n");
}

// Runs until SIGINT/SIGTERM; beats while the service is healthy. Returns the signal's name.
std::string run_until_signal(const fgc::Service& service, fgc::Liveness& liveness, const sigset_t& set) {
  std::time_t last_beat = 0;
  while (true) {
    const timespec tick{1, 0};
    siginfo_t info{};
    const int sig = sigtimedwait(&set, &info, &tick);
    if (sig == SIGINT || sig == SIGTERM) return sig == SIGTERM ? "SIGTERM" : "SIGINT";
    const std::time_t now = std::time(nullptr);
    if (now - last_beat >= kBeatEveryS && service.healthy()) {
      liveness.beat();
      last_beat = now;
    }
  }
}
}  // namespace

int main(int argc, char** argv) {
  std::string config_path;
  bool check_only = false;
  // NOLINTNEXTLINE(concurrency-mt-unsafe): read before any thread starts
  if (const char* env = std::getenv("FGC_CONFIG"); env != nullptr && *env != '\0') config_path = env;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if ((a == "--config" || a == "-c") && i + 1 < argc)
      config_path = argv[++i];
    else if (a.rfind("--config=", 0) == 0)
      config_path = a.substr(9);
    else if (a == "--check-config")
      check_only = true;
    else if (a == "--help" || a == "-h") {
      usage();
      return kExitStopped;
    } else {
      usage();
      return kExitConfig;
    }
  }
  if (config_path.empty()) config_path = "config/sim.toml";

  fgc::Config cfg;
  try {
    cfg = fgc::load_config(config_path, fgc::environment_overrides());
  } catch (const fgc::ConfigError& e) {
    std::fprintf(check_only ? stdout : stderr, "fgc-camera-service: %s (file %s)\n", e.what(), config_path.c_str());
    return kExitConfig;
  }
  if (check_only) {
    std::printf("%s: valid ([rig], [broker], [logging], [camera_service]: %zu camera(s))\n", config_path.c_str(),
                cfg.camera_service.cameras.size());
    return kExitStopped;
  }
  fgc::log::Level level = fgc::log::Level::info;
  fgc::log::parse_level(cfg.logging.level, level);
  fgc::log::configure(level, cfg.logging.format == "json");
  fgc::Liveness liveness = fgc::Liveness::from_environment();

  // Block the stop signals in every thread; the main thread waits for them synchronously.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  try {
    fgc::Service service(cfg, fgc::make_aravis_factory());
    service.start();
    const std::string sig = run_until_signal(service, liveness, set);
    fgc::log::info("main", sig + ": stopping");
    liveness.stopping();
    if (!service.stop(kStopBudgetMs)) {
      // A camera thread is still inside an Aravis call: do not wait for it, and do not run destructors
      // that would (the statuses and the clean disconnect have been sent already).
      std::fflush(stderr);
      std::_Exit(kExitStopped);
    }
  } catch (const fgc::SchemaError& e) {
    fgc::log::error("main", std::string("schemas: ") + e.what());
    return kExitConfig;
  } catch (const fgc::SpoolError& e) {
    fgc::log::error("main", std::string("spool: ") + e.what());
    return kExitConfig;
  } catch (const std::exception& e) {
    fgc::log::error("main", std::string("fatal: ") + e.what());
    return kExitFatal;
  }
  return kExitStopped;
}
