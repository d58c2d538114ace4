// Streams kept in the store for a resume: what a new session of a stream id
// finds there (its stored record, its newest tracker snapshot), whether the
// open asking for it matches what it was opened with, the tracker restored
// from the snapshot, and the close of a stream that is only in the store.
//
// The store keeps a stream open across a crash or a graceful restart, and
// while its session is released from memory (detached_release_s): opening
// the same id with the same open message restores the tracker from the
// snapshot and continues after its last frame. See session_registry.h for
// when streams are kept and released.
//
//   StoredStreams stored(store);  // store may be null: nothing is stored
//   MOANA_ASSIGN_OR_RETURN(std::optional<storage::StreamInfo> s, stored.FindOpen(id));
//   if (s) MOANA_ASSIGN_OR_RETURN(resume, stored.ResumePointFor(*s, record, caller_site));
//
// Thread-safe (the store is).
#ifndef MOANA_SERVER_STORED_STREAMS_H_
#define MOANA_SERVER_STORED_STREAMS_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/tracker/tracker.h"
#include "server/result_sink.h"
#include "storage/track_store.h"

namespace moana::server {

// Where a stored stream resumes: its newest snapshot.
struct ResumePoint {
  std::string snapshot;          // core::Tracker::Snapshot's blob
  int64_t last_frame_index = 0;  // the last frame the snapshot covers
  int64_t opened_unix_us = 0;    // when the stream was first opened
};

class StoredStreams {
 public:
  // `store` may be null: then nothing is stored and every lookup finds
  // nothing.
  explicit StoredStreams(std::shared_ptr<storage::TrackStore> store);

  bool has_store() const { return store_ != nullptr; }

  // The stored record of `stream_id` when it is stored and not closed;
  // nullopt when not stored (or no store), or closed (a re-open starts
  // fresh). UNAVAILABLE naming the stream when the store cannot be read.
  absl::StatusOr<std::optional<storage::StreamInfo>> FindOpen(const std::string& stream_id) const;

  // Where the open stored stream `stored` resumes for a new session opened
  // as `record` by a caller of `caller_site`: its newest snapshot; nullopt
  // when it has none (it starts again from its first frame). Errors:
  //   PERMISSION_DENIED   it is another site's and the caller has a token;
  //   FAILED_PRECONDITION it was opened with another open.site (without
  //                       tokens), open.options, open.calibration or
  //                       open.image_* (the field and values named);
  //   UNAVAILABLE         the snapshot cannot be read.
  absl::StatusOr<std::optional<ResumePoint>> ResumePointFor(const storage::StreamInfo& stored,
                                                           const StreamRecord& record,
                                                           const std::string& caller_site) const;

  // The tracker of `record` restored from `resume` (core::Tracker::Restore).
  // DATA_LOSS naming the stream and the snapshot's frame when the snapshot
  // cannot be restored.
  static absl::StatusOr<std::unique_ptr<core::Tracker>> Restore(
      const StreamRecord& record, std::shared_ptr<const core::Camera> camera,
      const ResumePoint& resume);

  // Queues the close of `stream_id` in the store, now (TrackStore::
  // CloseStream). Needs a store.
  absl::StatusOr<storage::Ticket> Close(const std::string& stream_id) const;

 private:
  std::shared_ptr<storage::TrackStore> store_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_STORED_STREAMS_H_
