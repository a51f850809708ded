// Logging sink. The level and tag are process configuration set once by main.
#include "shared/log.h"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <mutex>

namespace vabs {
namespace {

struct LogConfig {
  std::atomic<int> level{static_cast<int>(LogLevel::kInfo)};
  std::mutex mu;
  std::string tag = "vabs";
};

LogConfig& Config() {
  static LogConfig config;
  return config;
}

}  // namespace

void SetLogLevel(LogLevel level) { Config().level = static_cast<int>(level); }
LogLevel GetLogLevel() { return static_cast<LogLevel>(Config().level.load()); }

void SetLogTag(const std::string& tag) {
  std::lock_guard<std::mutex> lock(Config().mu);
  Config().tag = tag;
}

void LogLine(LogLevel level, const std::string& message) {
  static const char kLetters[] = "DIWE";
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const int ms = static_cast<int>(
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() %
      1000);
  std::tm tm;
  gmtime_r(&t, &tm);
  char stamp[32];
  std::strftime(stamp, sizeof(stamp), "%Y-%m-%dT%H:%M:%S", &tm);
  std::lock_guard<std::mutex> lock(Config().mu);
  std::fprintf(stderr, "%s.%03dZ %c %s: %s\n", stamp, ms, kLetters[static_cast<int>(level)],
               Config().tag.c_str(), message.c_str());
}

}  // namespace vabs
