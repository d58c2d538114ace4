// An in-memory ring buffer of per-frame tracking updates, numbered by one
// global sequence, that the live endpoints (SSE `events`, long-poll
// `updates`) read. The tracking path publishes into it; readers never touch
// the database, so a live client costs the tracker nothing but a copy.
//
//   UpdateHub hub(4096);
//   hub.Publish(update);                       // tracking worker thread
//   UpdateHub::Read r = hub.WaitAfter(after, absl::Now() + absl::Seconds(25));
//   if (r.behind) ... 410: the client must re-read from the store ...
//   for (const FrameUpdate& u : r.updates) Send(u);   // u.seq > after, in order
//
// Thread-safety: every method may be called from any thread. Publish takes
// one mutex for a move into the ring and a notify; it never blocks on a
// reader.
#ifndef MOANA_SERVER_HTTP_UPDATE_HUB_H_
#define MOANA_SERVER_HTTP_UPDATE_HUB_H_

#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

namespace moana::http {

// One trajectory point as the live API sends it.
struct LivePoint {
  int64_t track_id = 0;
  int64_t frame_index = 0;
  int64_t timestamp_us = 0;
  double x_m = 0, y_m = 0;  // ground plane
  double confidence = 0;
  bool interpolated = false;
};

// A track state change ("confirmed", "lost", "reidentified", "deleted").
struct LiveEvent {
  int64_t track_id = 0;
  std::string type;
  int64_t timestamp_us = 0;
};

// What one tracked frame (or a stream's open or close) changed.
struct FrameUpdate {
  int64_t seq = 0;  // set by Publish: 1, 2, ... across all streams
  std::string stream_id;
  std::string kind = "frame";  // "frame", "open" or "close"
  int64_t frame_index = 0;
  int64_t timestamp_us = 0;
  std::vector<LivePoint> points;
  std::vector<LiveEvent> events;
  // A self-calibrating stream's updates: "ground_m" (metres, from its
  // camera's adoption on) or "image_px" (pixels) for every point of the
  // update. Empty for other streams (their StreamJson space holds).
  std::string space;
};

class UpdateHub {
 public:
  // Keeps the newest `capacity` updates (>= 1).
  explicit UpdateHub(int capacity);

  // Numbers `update` with the next sequence number and keeps it, dropping the
  // oldest when full. Returns the number. After Close: dropped, returns 0.
  int64_t Publish(FrameUpdate update);

  struct Read {
    std::vector<FrameUpdate> updates;  // seq > after, ascending, at most max_updates
    // The updates right after `after` have been dropped from the ring: the
    // reader missed some and must start over from the store.
    bool behind = false;
    bool closed = false;      // the hub is closed (server shutting down)
    int64_t last_seq = 0;     // newest sequence number published so far
  };

  // Updates with seq > after, waiting until one exists, the deadline passes
  // (empty result) or the hub is closed. `after` < 0 means "from now": only
  // updates published after the call.
  Read WaitAfter(int64_t after, absl::Time deadline, int max_updates = 1000);

  // Wakes every waiter and refuses further publishing; readers get closed.
  void Close();

  int64_t last_seq() const;
  int capacity() const { return capacity_; }

 private:
  const int capacity_;
  mutable absl::Mutex mu_;
  std::deque<FrameUpdate> ring_ ABSL_GUARDED_BY(mu_);
  int64_t last_seq_ ABSL_GUARDED_BY(mu_) = 0;
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace moana::http

#endif  // MOANA_SERVER_HTTP_UPDATE_HUB_H_
