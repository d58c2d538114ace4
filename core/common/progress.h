// A one-line progress display for long work, written to stderr. It redraws in
// place on a terminal and prints a line every 10 % otherwise (logs, CI).
//
// Example:
//   Progress progress("track PETS09-S2L1", frames.size());
//   for (...) { ...; progress.Advance(); }
//   progress.Finish();
#ifndef MOANA_CORE_COMMON_PROGRESS_H_
#define MOANA_CORE_COMMON_PROGRESS_H_

#include <chrono>
#include <cstdint>
#include <string>

namespace moana::common {

class Progress {
 public:
  // `total` may be 0 when unknown. `enabled` false makes every call a no-op.
  Progress(std::string label, int64_t total, bool enabled = true);
  ~Progress();
  void Advance(int64_t steps = 1);
  // Prints the final line (count, elapsed seconds, rate). Idempotent.
  void Finish();

 private:
  void Draw(bool final_line);

  std::string label_;
  int64_t total_;
  int64_t done_ = 0;
  bool enabled_;
  bool tty_;
  bool finished_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_PROGRESS_H_
