// Purpose: the outgoing queue of the bus is bounded, against a real Mosquitto: with the broker stopped
// (SIGSTOP, so no PUBACK comes back) publishes past MqttBus::kMaxPending are refused, and once the
// broker runs again the queue drains and publishing works again.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <thread>

#include "bus.hpp"
#include "events.hpp"

namespace {
int free_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(s);
    return 0;  // no port: the test then cannot reach its broker and fails
  }
  socklen_t n = sizeof a;
  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(s);
  return ntohs(a.sin_port);
}

template <typename F>
bool eventually(F f, int ms) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
  while (std::chrono::steady_clock::now() < end) {
    if (f()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return f();
}
}  // namespace

TEST(BusQueue, IsBoundedWhileTheBrokerDoesNotAcknowledge) {
  const char* broker = "/usr/sbin/mosquitto";
  if (::access(broker, X_OK) != 0) GTEST_SKIP() << broker << " not installed";
  const int port = free_port();
  const auto conf = std::filesystem::temp_directory_path() / ("fgc-bus-queue-" + std::to_string(::getpid()) + ".conf");
  const passwd* pw = ::getpwuid(::geteuid());  // NOLINT(concurrency-mt-unsafe): one thread here, before the fork
  std::ofstream(conf) << "listener " << port << " 127.0.0.1\nallow_anonymous true\npersistence false\nuser "
                      << (pw != nullptr ? pw->pw_name : "root") << "\n";
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::execl(broker, broker, "-c", conf.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  fgc::BusOptions o;
  o.port = port;
  o.client_id = "fgc-test-bus-queue";
  fgc::MqttBus bus(o);
  bus.start();
  ASSERT_TRUE(eventually([&] { return bus.connected(); }, 10000));
  ASSERT_TRUE(bus.publish(fgc::event::kError, "fgc/t/error", "first", 5000));  // acknowledged

  ::kill(pid, SIGSTOP);  // alive, connected, silent: nothing is acknowledged any more
  int refused = 0;
  for (std::size_t i = 0; i < fgc::MqttBus::kMaxPending + 50; ++i)
    if (!bus.publish(fgc::event::kError, "fgc/t/error", "m" + std::to_string(i))) ++refused;
  EXPECT_EQ(refused, 50);
  EXPECT_EQ(bus.pending(), fgc::MqttBus::kMaxPending);

  ::kill(pid, SIGCONT);  // the PUBACKs come back: the queue drains and publishing works again
  EXPECT_TRUE(eventually([&] { return bus.pending() == 0; }, 20000)) << bus.pending() << " still pending";
  EXPECT_TRUE(bus.publish(fgc::event::kError, "fgc/t/error", "after", 5000));
  bus.stop();
  ::kill(pid, SIGTERM);
  ::waitpid(pid, nullptr, 0);
  std::filesystem::remove(conf);
}
