// A fixed pool of threads that runs the tracking work of every stream, so
// that no tracking (image decoding, Step) runs on a gRPC reactor thread.
// Each stream has at most one task queued or running at a time (its next
// frame is read only after its reply is written), so the queue is bounded by
// the number of streams.
//
//   WorkerPool pool(4);
//   pool.Submit([] { ... });
//   pool.Stop();  // runs what is queued, then joins
#ifndef MOANA_SERVER_WORKER_POOL_H_
#define MOANA_SERVER_WORKER_POOL_H_

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace moana::server {

class WorkerPool {
 public:
  // threads >= 1.
  explicit WorkerPool(int threads);
  ~WorkerPool();  // Stop()
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Queues `task`. After Stop() the task runs on the caller's thread, so that
  // nothing submitted is ever dropped. Thread-safe.
  void Submit(std::function<void()> task);
  // Runs every queued task, then joins the threads. Idempotent.
  void Stop();
  int threads() const { return static_cast<int>(threads_.size()); }
  // Tasks queued, not yet started.
  size_t queued() const;

 private:
  void Run();

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> queue_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_WORKER_POOL_H_
