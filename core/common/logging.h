// Minimal leveled logging to stderr. Debian 12's Abseil has no absl/log.
// Thread-safe: each message is formatted first and written with one call.
//
// Example:
//   MOANA_LOG(INFO) << "tracking " << seq.name << " (" << n << " frames)";
#ifndef MOANA_CORE_COMMON_LOGGING_H_
#define MOANA_CORE_COMMON_LOGGING_H_

#include <sstream>

namespace moana::common {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

// Messages below this level are dropped. Default kInfo; MOANA_LOG_LEVEL in the
// environment (debug, info, warning, error) overrides it at first use.
LogLevel MinLogLevel();
void SetMinLogLevel(LogLevel level);

class LogMessage {
 public:
  LogMessage(LogLevel level, const char* file, int line);
  ~LogMessage();
  LogMessage(const LogMessage&) = delete;
  LogMessage& operator=(const LogMessage&) = delete;
  std::ostream& stream() { return stream_; }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};

// Swallows the stream when the level is disabled.
struct LogVoidify {
  void operator&(std::ostream&) {}
};

}  // namespace moana::common

#define MOANA_LOG_LEVEL_DEBUG ::moana::common::LogLevel::kDebug
#define MOANA_LOG_LEVEL_INFO ::moana::common::LogLevel::kInfo
#define MOANA_LOG_LEVEL_WARNING ::moana::common::LogLevel::kWarning
#define MOANA_LOG_LEVEL_ERROR ::moana::common::LogLevel::kError

#define MOANA_LOG(severity)                                                   \
  (MOANA_LOG_LEVEL_##severity < ::moana::common::MinLogLevel())               \
      ? (void)0                                                               \
      : ::moana::common::LogVoidify() &                                       \
            ::moana::common::LogMessage(MOANA_LOG_LEVEL_##severity, __FILE__, \
                                        __LINE__)                             \
                .stream()

#endif  // MOANA_CORE_COMMON_LOGGING_H_
