// A fixed pool of threads that runs the tracking work of every stream, so
// that no tracking (image decoding, Step) runs on a gRPC reactor thread.
//
// Fairness: each task is submitted under a key (the tracking service uses
// one key per Track call). Tasks of one key start in the order they were
// submitted; keys that have tasks waiting are served round-robin, one task
// each per turn. So a key whose tasks wait is passed over at most once by
// every other key with work before one of its own starts, however many
// tasks another key queues: one heavy stream cannot starve the others.
// The tracking service also keeps at most one task per stream queued or
// running (its next frame is read only after its reply is written), so the
// queue is bounded by the number of streams; the pool does not rely on it.
// counts() reports both bounds as counts, for tests and diagnostics.
//
//   WorkerPool pool(4);
//   pool.Submit(stream_key, [] { ... });
//   pool.Stop();  // runs what is queued, then joins
#ifndef MOANA_SERVER_WORKER_POOL_H_
#define MOANA_SERVER_WORKER_POOL_H_

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <vector>

namespace moana::server {

class WorkerPool {
 public:
  // What the pool has done since it started, as counts.
  struct Counts {
    uint64_t tasks_started = 0;
    // The most times any one key with a task waiting was passed over (other
    // keys' tasks started) before one of its own started. Round-robin keeps
    // it below the number of keys with work at once.
    uint64_t max_passed_over = 0;
    // The most tasks one key had waiting at once.
    uint64_t max_queued_per_key = 0;
  };

  // threads >= 1.
  explicit WorkerPool(int threads);
  ~WorkerPool();  // Stop()
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Queues `task` under `key` (see the fairness contract above). After
  // Stop() the task runs on the caller's thread, so that nothing submitted
  // is ever dropped. Several tasks of one key may run at once on different
  // threads; only their start order is FIFO. Thread-safe.
  void Submit(uint64_t key, std::function<void()> task);
  // Queues `task` under a key of its own: tasks submitted this way start in
  // submission order among themselves. Thread-safe.
  void Submit(std::function<void()> task);
  // Runs every queued task, then joins the threads. Idempotent.
  void Stop();
  int threads() const { return static_cast<int>(threads_.size()); }
  // Tasks queued, not yet started.
  size_t queued() const;
  Counts counts() const;

 private:
  // The tasks of one key that have not started yet.
  struct Lane {
    std::deque<std::function<void()>> tasks;
    uint64_t passed_over = 0;  // other keys' starts since this lane last started one
  };

  void Run();

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::unordered_map<uint64_t, Lane> lanes_;  // keys with tasks waiting only
  std::deque<uint64_t> turns_;                // those keys, in round-robin order
  size_t queued_ = 0;
  uint64_t next_own_key_ = uint64_t{1} << 63;  // Submit(task)'s keys
  Counts counts_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_WORKER_POOL_H_
