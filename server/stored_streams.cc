// Resuming streams from the store (see stored_streams.h).
#include "server/stored_streams.h"

#include <algorithm>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/logging.h"
#include "core/tracker/tracker_options.h"
#include "server/access.h"
#include "server/convert.h"
#include "storage/quoted_input.h"

namespace moana::server {
namespace {

absl::Status Mismatch(const std::string& id, const std::string& field,
                      const std::string& detail) {
  return absl::FailedPreconditionError(absl::StrCat(
      field, ": differs from what stream_id ", storage::QuoteInput(id),
      " was opened with before the server restarted", detail,
      "; open it with the same values, or use another stream_id"));
}

// " (now a=1, stored a=2)": the first differing key=value of two options
// texts (core::TrackerOptionsText).
std::string FirstOptionDifference(const std::string& now_text, const std::string& stored_text) {
  const std::vector<std::string> now = absl::StrSplit(now_text, ' ');
  const std::vector<std::string> before = absl::StrSplit(stored_text, ' ');
  for (size_t i = 0; i < std::max(now.size(), before.size()); ++i) {
    const std::string a = i < now.size() ? now[i] : "";
    const std::string b = i < before.size() ? before[i] : "";
    if (a != b) {
      return absl::StrCat(" (now ", a.empty() ? "(none)" : a, ", stored ",
                          b.empty() ? "(none)" : b, ")");
    }
  }
  return "";
}

// OK when the open of `record` asks for what `stored` was opened with.
absl::Status CheckSameOpen(const storage::StreamInfo& stored, const StreamRecord& record,
                           const std::string& caller_site) {
  const std::string& id = record.stream_id;
  if (stored.site != record.site) {
    const absl::Status site = CheckStreamSite(id, stored.site, caller_site);
    if (!site.ok()) return site;
    return absl::FailedPreconditionError(
        absl::StrCat("open.site ", storage::QuoteInput(record.site), ": stream_id ",
                     storage::QuoteInput(id), " is stored for site ",
                     storage::QuoteInput(stored.site)));
  }
  const std::string options_text = core::TrackerOptionsText(record.options);
  if (options_text != stored.options) {
    return Mismatch(id, "open.options", FirstOptionDifference(options_text, stored.options));
  }
  if (record.calibration != stored.calibration) return Mismatch(id, "open.calibration", "");
  if (record.image_width != stored.image_width || record.image_height != stored.image_height) {
    return Mismatch(id, "open.image_width x open.image_height",
                    absl::StrCat(" (now ", record.image_width, "x", record.image_height,
                                 ", stored ", stored.image_width, "x", stored.image_height, ")"));
  }
  return absl::OkStatus();
}

}  // namespace

StoredStreams::StoredStreams(std::shared_ptr<storage::TrackStore> store)
    : store_(std::move(store)) {}

absl::StatusOr<std::optional<storage::StreamInfo>> StoredStreams::FindOpen(
    const std::string& stream_id) const {
  if (store_ == nullptr) return std::nullopt;
  absl::StatusOr<storage::StreamInfo> stored = store_->GetStream(stream_id);
  if (absl::IsNotFound(stored.status())) return std::nullopt;
  if (!stored.ok()) {
    return absl::UnavailableError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id),
                                               ": reading its stored record: ",
                                               stored.status().message()));
  }
  if (stored->closed_at_us.has_value()) return std::nullopt;
  return *std::move(stored);
}

absl::StatusOr<std::optional<ResumePoint>> StoredStreams::ResumePointFor(
    const storage::StreamInfo& stored, const StreamRecord& record,
    const std::string& caller_site) const {
  const std::string& id = record.stream_id;
  absl::StatusOr<storage::SnapshotRecord> snapshot = store_->LatestSnapshot(id);
  if (absl::IsNotFound(snapshot.status())) {
    MOANA_LOG(INFO) << "stream " << id
                    << " is stored but has no snapshot: it starts again from its first frame";
    return std::nullopt;
  }
  if (!snapshot.ok()) {
    return absl::UnavailableError(absl::StrCat("stream_id ", storage::QuoteInput(id),
                                               ": reading its snapshot: ",
                                               snapshot.status().message()));
  }
  absl::Status same = CheckSameOpen(stored, record, caller_site);
  if (!same.ok()) return same;
  return ResumePoint{std::move(snapshot->blob), snapshot->last_frame_index, stored.opened_at_us};
}

absl::StatusOr<std::unique_ptr<core::Tracker>> StoredStreams::Restore(
    const StreamRecord& record, std::shared_ptr<const core::Camera> camera,
    const ResumePoint& resume) {
  absl::StatusOr<std::unique_ptr<core::Tracker>> tracker =
      core::Tracker::Restore(record.options, std::move(camera), resume.snapshot);
  if (!tracker.ok()) {
    return absl::DataLossError(absl::StrCat(
        "stream_id ", storage::QuoteInput(record.stream_id), ": its snapshot at frame ",
        resume.last_frame_index, " cannot be restored: ", tracker.status().message()));
  }
  MOANA_LOG(INFO) << "stream " << record.stream_id << " restored from its snapshot at frame "
                  << resume.last_frame_index;
  return tracker;
}

absl::StatusOr<storage::Ticket> StoredStreams::Close(const std::string& stream_id) const {
  return store_->CloseStream(stream_id, NowUnixMicros());
}

}  // namespace moana::server
