// Minimal thread-safe logging to stderr: "2026-12-12T13:45:01.123Z I coordinator: message".
// The process name and level are set once in main; no other global state.
#pragma once

#include <sstream>
#include <string>

namespace vabs {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

// Sets the minimum level and the tag printed on every line (usually the subcommand).
void SetLogLevel(LogLevel level);
void SetLogTag(const std::string& tag);
LogLevel GetLogLevel();
void LogLine(LogLevel level, const std::string& message);

namespace internal {
class LogMessage {
 public:
  explicit LogMessage(LogLevel level) : level_(level) {}
  ~LogMessage() { LogLine(level_, stream_.str()); }
  std::ostringstream& stream() { return stream_; }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};
}  // namespace internal

}  // namespace vabs

#define VABS_LOG(level)                                                     \
  if (::vabs::LogLevel::k##level < ::vabs::GetLogLevel()) {                 \
  } else                                                                    \
    ::vabs::internal::LogMessage(::vabs::LogLevel::k##level).stream()
