#include "server/worker_pool.h"

#include <pthread.h>

#include <algorithm>
#include <utility>

namespace moana::server {

WorkerPool::WorkerPool(int threads) {
  if (threads < 1) threads = 1;
  for (int i = 0; i < threads; ++i) {
    threads_.emplace_back([this] {
      // Named, so that load_bench can tell the tracking workers' CPU time
      // (/proc/PID/task/TID/comm) from gRPC's and the store's.
      pthread_setname_np(pthread_self(), "moana-worker");
      Run();
    });
  }
}

WorkerPool::~WorkerPool() { Stop(); }

void WorkerPool::Submit(uint64_t key, std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!stopping_) {
      Lane& lane = lanes_[key];
      if (lane.tasks.empty()) turns_.push_back(key);
      lane.tasks.push_back(std::move(task));
      ++queued_;
      counts_.max_queued_per_key = std::max<uint64_t>(counts_.max_queued_per_key,
                                                      lane.tasks.size());
      cv_.notify_one();
      return;
    }
  }
  task();
}

void WorkerPool::Submit(std::function<void()> task) {
  uint64_t key;
  {
    std::lock_guard<std::mutex> lock(mu_);
    key = next_own_key_++;
  }
  Submit(key, std::move(task));
}

void WorkerPool::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return;
    stopping_ = true;
  }
  cv_.notify_all();
  for (std::thread& t : threads_) t.join();
}

size_t WorkerPool::queued() const {
  std::lock_guard<std::mutex> lock(mu_);
  return queued_;
}

WorkerPool::Counts WorkerPool::counts() const {
  std::lock_guard<std::mutex> lock(mu_);
  return counts_;
}

void WorkerPool::Run() {
  for (;;) {
    std::function<void()> task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !turns_.empty(); });
      if (turns_.empty()) return;  // stopping and drained
      const uint64_t key = turns_.front();
      turns_.pop_front();
      auto it = lanes_.find(key);
      Lane& lane = it->second;
      task = std::move(lane.tasks.front());
      lane.tasks.pop_front();
      --queued_;
      ++counts_.tasks_started;
      // Every other key still waiting has been passed over once more.
      for (uint64_t other : turns_) {
        Lane& waiting = lanes_[other];
        counts_.max_passed_over = std::max(counts_.max_passed_over, ++waiting.passed_over);
      }
      if (lane.tasks.empty()) {
        lanes_.erase(it);
      } else {
        lane.passed_over = 0;
        turns_.push_back(key);
      }
    }
    task();
  }
}

}  // namespace moana::server
