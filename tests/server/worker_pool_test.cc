// The worker pool's fairness, by counts and order only: with one thread held
// busy while a heavy key queues many tasks and light keys one each, the
// light tasks start within one round of the heavy key's, not after its
// backlog; tasks of one key start in submission order.
#include "server/worker_pool.h"

#include <condition_variable>
#include <mutex>
#include <vector>

#include "gtest/gtest.h"

namespace moana::server {
namespace {

// Holds the pool's only thread until Open(), so that everything submitted
// meanwhile is queued before any of it starts.
class Gate {
 public:
  void Wait() {
    std::unique_lock<std::mutex> lock(mu_);
    entered_ = true;
    cv_.notify_all();
    cv_.wait(lock, [this] { return open_; });
  }
  void AwaitEntered() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return entered_; });
  }
  void Open() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = true;
    cv_.notify_all();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool entered_ = false;
  bool open_ = false;
};

struct Started {
  uint64_t key;
  int seq;  // the task's place among its key's submissions
};

constexpr uint64_t kHeavy = 1;
constexpr int kHeavyTasks = 50;
constexpr uint64_t kLight[] = {2, 3, 4};

TEST(WorkerPoolTest, LightKeysStartWithinOneRoundOfAHeavyKeysBacklog) {
  WorkerPool pool(1);
  Gate gate;
  pool.Submit(99, [&] { gate.Wait(); });
  gate.AwaitEntered();

  std::mutex mu;
  std::vector<Started> order;
  auto task = [&](uint64_t key, int seq) {
    return [&, key, seq] {
      std::lock_guard<std::mutex> lock(mu);
      order.push_back({key, seq});
    };
  };
  for (int i = 0; i < kHeavyTasks; ++i) pool.Submit(kHeavy, task(kHeavy, i));
  for (uint64_t key : kLight) pool.Submit(key, task(key, 0));
  EXPECT_EQ(pool.queued(), static_cast<size_t>(kHeavyTasks + 3));
  gate.Open();
  pool.Stop();

  ASSERT_EQ(order.size(), static_cast<size_t>(kHeavyTasks + 3));
  int heavy_seen = 0;
  int next_heavy = 0;
  for (const Started& s : order) {
    if (s.key == kHeavy) {
      EXPECT_EQ(s.seq, next_heavy++) << "a key's tasks started out of order";
      ++heavy_seen;
    } else {
      // Submitted after the whole heavy backlog, yet passed over by it at
      // most once: the heavy key gets one turn per round.
      EXPECT_LE(heavy_seen, 1) << "light key " << s.key << " waited behind " << heavy_seen
                               << " heavy tasks";
    }
  }
  const WorkerPool::Counts counts = pool.counts();
  EXPECT_EQ(counts.tasks_started, static_cast<uint64_t>(kHeavyTasks + 4));
  EXPECT_EQ(counts.max_queued_per_key, static_cast<uint64_t>(kHeavyTasks));
  // Four keys had work at once: none was passed over more than three times.
  EXPECT_LE(counts.max_passed_over, 3u);
}

TEST(WorkerPoolTest, TasksWithoutAKeyStartInSubmissionOrder) {
  WorkerPool pool(1);
  Gate gate;
  pool.Submit([&] { gate.Wait(); });
  gate.AwaitEntered();
  std::vector<int> order;  // one thread runs them all: no lock needed
  for (int i = 0; i < 20; ++i) pool.Submit([&order, i] { order.push_back(i); });
  gate.Open();
  pool.Stop();
  ASSERT_EQ(order.size(), 20u);
  for (int i = 0; i < 20; ++i) EXPECT_EQ(order[i], i);
}

TEST(WorkerPoolTest, ATaskSubmittedAfterStopRunsOnTheCaller) {
  WorkerPool pool(2);
  pool.Stop();
  bool ran = false;
  pool.Submit(7, [&] { ran = true; });
  EXPECT_TRUE(ran);
  EXPECT_EQ(pool.counts().tasks_started, 0u);
}

}  // namespace
}  // namespace moana::server
