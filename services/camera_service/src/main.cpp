// Purpose: entry point of fgc-camera-service: parse arguments, load the config, run until SIGINT/SIGTERM.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "config.hpp"
#include "device.hpp"
#include "log.hpp"
#include "schema_registry.hpp"
#include "service.hpp"
#include "spool.hpp"

namespace {
void usage() {
  std::fprintf(stderr,
               "usage: fgc-camera-service [--config PATH]\n"
               "  PATH defaults to $FGC_CONFIG, then config/sim.toml (relative to the working directory).\n");
}
}  // namespace

int main(int argc, char** argv) {
  std::string config_path;
  // NOLINTNEXTLINE(concurrency-mt-unsafe): read before any thread starts
  if (const char* env = std::getenv("FGC_CONFIG"); env != nullptr && *env != '\0') config_path = env;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if ((a == "--config" || a == "-c") && i + 1 < argc)
      config_path = argv[++i];
    else if (a.rfind("--config=", 0) == 0)
      config_path = a.substr(9);
    else if (a == "--help" || a == "-h") {
      usage();
      return 0;
    } else {
      usage();
      return 2;
    }
  }
  if (config_path.empty()) config_path = "config/sim.toml";

  fgc::Config cfg;
  try {
    cfg = fgc::load_config(config_path, fgc::environment_overrides());
  } catch (const fgc::ConfigError& e) {
    std::fprintf(stderr, "fgc-camera-service: %s (file %s)\n", e.what(), config_path.c_str());
    return 2;
  }
  fgc::log::Level level = fgc::log::Level::info;
  fgc::log::parse_level(cfg.log_level, level);
  fgc::log::configure(level, cfg.log_format == "json");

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
    int sig = 0;
    sigwait(&set, &sig);
    fgc::log::info("main", std::string(sig == SIGTERM ? "SIGTERM" : "SIGINT") + ": stopping");
    service.stop();
  } catch (const fgc::SchemaError& e) {
    fgc::log::error("main", std::string("schemas: ") + e.what());
    return 2;
  } catch (const fgc::SpoolError& e) {
    fgc::log::error("main", std::string("spool: ") + e.what());
    return 2;
  } catch (const std::exception& e) {
    fgc::log::error("main", std::string("fatal: ") + e.what());
    return 1;
  }
  return 0;
}
