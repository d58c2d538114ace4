#include "core/common/progress.h"

#include <unistd.h>

#include <cstdio>

namespace moana::common {

Progress::Progress(std::string label, int64_t total, bool enabled)
    : label_(std::move(label)),
      total_(total),
      enabled_(enabled),
      tty_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

Progress::~Progress() { Finish(); }

void Progress::Advance(int64_t steps) {
  if (!enabled_ || finished_) return;
  done_ += steps;
  const auto now = std::chrono::steady_clock::now();
  if (tty_) {
    if (now - last_draw_ > std::chrono::milliseconds(100)) {
      last_draw_ = now;
      Draw(false);
    }
  } else if (total_ > 0) {
    const int decile = static_cast<int>(10 * done_ / total_);
    if (decile != last_decile_ && decile < 10) {
      last_decile_ = decile;
      Draw(false);
    }
  }
}

void Progress::Finish() {
  if (!enabled_ || finished_) return;
  finished_ = true;
  Draw(true);
}

void Progress::Draw(bool final_line) {
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = seconds > 0 ? done_ / seconds : 0.0;
  char line[256];
  if (total_ > 0) {
    std::snprintf(line, sizeof(line), "%s: %lld/%lld (%3.0f%%) %.1f s, %.1f/s", label_.c_str(),
                  static_cast<long long>(done_), static_cast<long long>(total_),
                  100.0 * done_ / total_, seconds, rate);
  } else {
    std::snprintf(line, sizeof(line), "%s: %lld %.1f s, %.1f/s", label_.c_str(),
                  static_cast<long long>(done_), seconds, rate);
  }
  if (tty_) {
    std::fprintf(stderr, "\r\033[K%s%s", line, final_line ? "\n" : "");
  } else {
    std::fprintf(stderr, "%s\n", line);
  }
  std::fflush(stderr);
}

}  // namespace moana::common
