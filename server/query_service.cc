// The query RPCs of TrackerServiceImpl (QueryTrajectories, GetTrack,
// TracksActiveAt, GetGallery) and the store's part of GetServerStatus: they
// read the storage::TrackStore on the query pool, so that no database read
// runs on a gRPC thread.
#include <cmath>
#include <map>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "server/access.h"
#include "server/convert.h"
#include "server/status_util.h"
#include "server/tracker_service.h"
#include "storage/polygon.h"
#include "storage/quoted_input.h"

namespace moana::server {
namespace {

constexpr int32_t kDefaultPageSize = 1000;
// A page of TrackPoint messages stays near 1 MB, under gRPC's default 4 MB.
constexpr int32_t kMaxPageSize = 10000;

absl::Status CheckTrackId(int64_t track_id) {
  if (track_id > 0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat("track_id is ", track_id, ": must be > 0"));
}

v1::TrackState StateToProto(storage::TrackState s) {
  switch (s) {
    case storage::TrackState::kActive: return v1::TRACK_STATE_ACTIVE;
    case storage::TrackState::kLost: return v1::TRACK_STATE_LOST;
    case storage::TrackState::kDeleted: return v1::TRACK_STATE_DELETED;
  }
  return v1::TRACK_STATE_UNSPECIFIED;
}

void SummaryToProto(const storage::TrackInfo& t, v1::TrackSummary* out) {
  out->set_stream_id(t.stream_id);
  out->set_track_id(t.track_id);
  out->set_first_seen_us(t.first_seen_us);
  out->set_last_seen_us(t.last_seen_us);
  out->set_state(StateToProto(t.state));
  out->set_length(t.length);
}

void PointToProto(const std::string& stream_id, const storage::PointRecord& p, bool has_ground,
                  v1::TrackPoint* q) {
  q->set_stream_id(stream_id);
  q->set_track_id(p.track_id);
  q->set_frame_index(p.frame_index);
  q->set_timestamp_us(p.timestamp_us);
  q->set_timestamp_s(TimestampSeconds(p.timestamp_us));
  v1::Box* b = q->mutable_box();
  b->set_left(p.box.left);
  b->set_top(p.box.top);
  b->set_width(p.box.width);
  b->set_height(p.box.height);
  q->set_has_ground(has_ground);
  if (has_ground) {
    q->set_ground_x_m(p.ground_x_m);
    q->set_ground_y_m(p.ground_y_m);
  }
  q->set_confidence(p.confidence);
  q->set_interpolated(p.interpolated);
}

// NOT_FOUND naming the track when none of `stream_ids` has `track_id` stored.
absl::Status CheckTrackKnown(storage::TrackStore& store, const std::vector<std::string>& stream_ids,
                             int64_t track_id) {
  for (const std::string& id : stream_ids) {
    absl::StatusOr<storage::TrackInfo> t = store.GetTrack(id, track_id);
    if (t.ok()) return absl::OkStatus();
    if (!absl::IsNotFound(t.status())) return t.status();
  }
  return absl::NotFoundError(absl::StrCat(
      "track_id ", track_id, ": unknown track (no stored data ",
      stream_ids.size() == 1 ? absl::StrCat("in stream_id ", storage::QuoteInput(stream_ids[0]))
                             : std::string("in any stream of the caller's site"),
      ")"));
}

// A stream has ground coordinates when it was opened with a calibration.
bool HasGround(const storage::StreamInfo& s) { return !s.calibration.empty(); }

// A point has ground coordinates when its stream has a camera, or when it
// was tracked with its stream's self-calibrated camera (a stream opened
// without one, with self_calibrate: from the adoption on).
bool PointHasGround(const storage::StreamInfo& s, const storage::PointRecord& p) {
  return HasGround(s) || (!s.self_calibration.empty() && p.metric);
}

}  // namespace

void TrackerServiceImpl::SetStore(std::shared_ptr<storage::TrackStore> store, std::string path,
                                  std::shared_ptr<SqliteResultSink> store_sink,
                                  WorkerPool* query_pool) {
  store_ = std::move(store);
  store_path_ = std::move(path);
  store_sink_ = std::move(store_sink);
  query_pool_ = query_pool;
  snapshot_interval_ = store_ != nullptr ? options_.snapshot_interval_frames : 0;
}

void TrackerServiceImpl::FillStoreStatus(v1::StoreStatus* out) const {
  const storage::StoreHealth h = store_->health();
  out->set_path(store_path_);
  if (!h.last_error.ok()) {
    out->set_last_error(std::string(h.last_error.message()));
    out->set_last_error_unix_us(absl::ToUnixMicros(h.last_error_time));
  }
  if (!h.writer_status.ok()) out->set_writer_status(std::string(h.writer_status.message()));
  out->set_queued_items(h.queued_items);
  out->set_queued_points(h.queued_points);
  out->set_queued_bytes(h.queued_bytes);
  out->set_max_queued_bytes(h.max_queued_bytes);
  out->set_committed_batches(h.committed_batches);
  out->set_committed_points(h.committed_points);
  out->set_failed_items(h.failed_items);
  out->set_failed_points(h.failed_points);
  out->set_rejected_full(h.rejected_full);
  out->set_durable_through(h.durable_through);
  if (store_sink_ != nullptr) {
    out->set_sink_write_errors(store_sink_->write_errors());
    out->set_sink_dropped_points(store_sink_->dropped_points());
  }
}

grpc::ServerUnaryReactor* TrackerServiceImpl::RunQuery(
    grpc::CallbackServerContext* context, const char* rpc,
    std::function<absl::Status(const std::string& site)> query) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) return FinishUnary(context, site.status());
  if (store_ == nullptr || query_pool_ == nullptr) {
    return FinishUnary(context,
                       absl::FailedPreconditionError(absl::StrCat(
                           rpc, ": this server has no trajectory database (start moana-server "
                                "with --db PATH or db_path in its config file)")));
  }
  if (shutting_down()) {
    return FinishUnary(context, absl::UnavailableError("server is shutting down"));
  }
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  query_pool_->Submit([this, reactor, site = *std::move(site), query = std::move(query)] {
    const absl::Status st = query(site);
    if (!st.ok()) metrics_->RecordError(st.code());
    reactor->Finish(ToGrpcStatus(st));
  });
  return reactor;
}

absl::StatusOr<storage::StreamInfo> TrackerServiceImpl::StoredStream(
    const std::string& stream_id, const std::string& caller_site) const {
  absl::StatusOr<storage::StreamInfo> s = store_->GetStream(stream_id);
  if (absl::IsNotFound(s.status())) {
    return absl::NotFoundError(
        absl::StrCat("stream_id ", storage::QuoteInput(stream_id), ": unknown stream (no stored data)"));
  }
  if (!s.ok()) return s.status();
  absl::Status access = CheckStreamSite(stream_id, s->site, caller_site);
  if (!access.ok()) return access;
  return s;
}

grpc::ServerUnaryReactor* TrackerServiceImpl::QueryTrajectories(
    grpc::CallbackServerContext* context, const v1::QueryTrajectoriesRequest* request,
    v1::QueryTrajectoriesResponse* response) {
  return RunQuery(context, "QueryTrajectories", [this, request, response](const std::string& site) {
    return DoQueryTrajectories(*request, site, response);
  });
}

grpc::ServerUnaryReactor* TrackerServiceImpl::GetTrack(grpc::CallbackServerContext* context,
                                                       const v1::GetTrackRequest* request,
                                                       v1::GetTrackResponse* response) {
  return RunQuery(context, "GetTrack", [this, request, response](const std::string& site) {
    return DoGetTrack(*request, site, response);
  });
}

grpc::ServerUnaryReactor* TrackerServiceImpl::TracksActiveAt(
    grpc::CallbackServerContext* context, const v1::TracksActiveAtRequest* request,
    v1::TracksActiveAtResponse* response) {
  return RunQuery(context, "TracksActiveAt", [this, request, response](const std::string& site) {
    return DoTracksActiveAt(*request, site, response);
  });
}

grpc::ServerUnaryReactor* TrackerServiceImpl::GetGallery(grpc::CallbackServerContext* context,
                                                         const v1::GetGalleryRequest* request,
                                                         v1::GetGalleryResponse* response) {
  return RunQuery(context, "GetGallery", [this, request, response](const std::string& site) {
    return DoGetGallery(*request, site, response);
  });
}

absl::Status TrackerServiceImpl::DoQueryTrajectories(const v1::QueryTrajectoriesRequest& r,
                                                     const std::string& caller_site,
                                                     v1::QueryTrajectoriesResponse* out) const {
  storage::PointQuery q;
  // Field checks first, in field order, before touching the store.
  if (!r.stream_id().empty()) {
    absl::Status st = CheckStreamId(r.stream_id(), "stream_id");
    if (!st.ok()) return st;
  }
  if (r.start_timestamp_us() != 0) q.start_us = r.start_timestamp_us();
  if (r.end_timestamp_us() != 0) q.end_us = r.end_timestamp_us();
  if (q.start_us >= q.end_us) {
    return absl::InvalidArgumentError(absl::StrCat(
        "end_timestamp_us ", r.end_timestamp_us(), ": must be > start_timestamp_us ",
        r.start_timestamp_us(), " (0 = unbounded)"));
  }
  if (r.has_rect()) {
    const v1::GroundRect& g = r.rect();
    if (!std::isfinite(g.min_x_m()) || !std::isfinite(g.min_y_m()) ||
        !std::isfinite(g.max_x_m()) || !std::isfinite(g.max_y_m())) {
      return absl::InvalidArgumentError("rect: every bound must be finite");
    }
    if (g.min_x_m() > g.max_x_m() || g.min_y_m() > g.max_y_m()) {
      return absl::InvalidArgumentError(
          absl::StrCat("rect: min (", g.min_x_m(), ", ", g.min_y_m(), ") must be <= max (",
                       g.max_x_m(), ", ", g.max_y_m(), ")"));
    }
    q.rect = storage::GroundRect{g.min_x_m(), g.min_y_m(), g.max_x_m(), g.max_y_m()};
  }
  // Bounded before it is copied; then simple, or the point-in-polygon
  // filter's answer means nothing.
  if (r.polygon_size() > static_cast<int>(storage::kMaxPolygonVertices)) {
    return absl::InvalidArgumentError(absl::StrCat("polygon: has ", r.polygon_size(),
                                                   " vertices (3 to ",
                                                   storage::kMaxPolygonVertices, ", or none)"));
  }
  for (const v1::GroundVertex& v : r.polygon()) q.polygon.push_back({v.x_m(), v.y_m()});
  absl::Status polygon = storage::CheckSimplePolygon(q.polygon, "polygon");
  if (!polygon.ok()) return polygon;
  if (r.has_track_id()) {
    absl::Status st = CheckTrackId(r.track_id());
    if (!st.ok()) return st;
    q.track_id = r.track_id();
  }
  if (r.page_size() < 0 || r.page_size() > kMaxPageSize) {
    return absl::InvalidArgumentError(absl::StrCat("page_size is ", r.page_size(),
                                                   ": must be in 0..", kMaxPageSize,
                                                   " (0 = ", kDefaultPageSize, ")"));
  }
  q.page_size = r.page_size() == 0 ? kDefaultPageSize : r.page_size();
  q.page_token = r.page_token();
  const bool region = q.rect.has_value() || !q.polygon.empty();

  // The streams, and which have ground coordinates.
  std::map<std::string, storage::StreamInfo> streams;
  if (!r.stream_id().empty()) {
    absl::StatusOr<storage::StreamInfo> s = StoredStream(r.stream_id(), caller_site);
    if (!s.ok()) return s.status();
    if (region && !HasGround(*s)) {
      return absl::FailedPreconditionError(absl::StrCat(
          r.has_rect() ? "rect" : "polygon", ": stream_id ", storage::QuoteInput(r.stream_id()),
          " has no camera calibration, so its points have no ground coordinates"));
    }
    streams[s->stream_id] = *s;
    q.stream_ids = {r.stream_id()};
  } else {
    absl::StatusOr<std::vector<storage::StreamInfo>> all = store_->ListStreams(caller_site);
    if (!all.ok()) return all.status();
    for (const storage::StreamInfo& s : *all) {
      // A region selects among the streams that have a ground plane.
      if (region && !HasGround(s)) continue;
      streams[s.stream_id] = s;
      q.stream_ids.push_back(s.stream_id);
    }
    if (q.stream_ids.empty() && !q.track_id.has_value()) {
      return absl::OkStatus();  // nothing stored for this site
    }
  }
  if (q.track_id.has_value()) {
    absl::Status known = CheckTrackKnown(*store_, q.stream_ids, *q.track_id);
    if (!known.ok()) return known;
  }
  absl::StatusOr<storage::PointPage> page = store_->QueryPoints(q);
  if (!page.ok()) return page.status();
  for (const storage::StoredPoint& p : page->points) {
    auto s = streams.find(p.stream_id);
    PointToProto(p.stream_id, p.point, s != streams.end() && PointHasGround(s->second, p.point),
                 out->add_points());
  }
  out->set_next_page_token(page->next_page_token);
  return absl::OkStatus();
}

absl::Status TrackerServiceImpl::DoGetTrack(const v1::GetTrackRequest& r,
                                            const std::string& caller_site,
                                            v1::GetTrackResponse* out) const {
  absl::Status st = CheckStreamId(r.stream_id(), "stream_id");
  if (st.ok()) st = CheckTrackId(r.track_id());
  if (!st.ok()) return st;
  absl::StatusOr<storage::StreamInfo> s = StoredStream(r.stream_id(), caller_site);
  if (!s.ok()) return s.status();
  absl::StatusOr<storage::TrackInfo> track = store_->GetTrack(r.stream_id(), r.track_id());
  if (!track.ok()) return track.status();
  absl::StatusOr<std::vector<storage::PointRecord>> points =
      store_->GetTrackPoints(r.stream_id(), r.track_id());
  if (!points.ok()) return points.status();
  SummaryToProto(*track, out->mutable_track());
  for (const storage::PointRecord& p : *points) {
    PointToProto(r.stream_id(), p, PointHasGround(*s, p), out->add_points());
  }
  return absl::OkStatus();
}

absl::Status TrackerServiceImpl::DoTracksActiveAt(const v1::TracksActiveAtRequest& r,
                                                  const std::string& caller_site,
                                                  v1::TracksActiveAtResponse* out) const {
  absl::Status st = CheckStreamId(r.stream_id(), "stream_id");
  if (!st.ok()) return st;
  absl::StatusOr<storage::StreamInfo> s = StoredStream(r.stream_id(), caller_site);
  if (!s.ok()) return s.status();
  absl::StatusOr<std::vector<storage::TrackInfo>> tracks =
      store_->TracksActiveAt(r.stream_id(), r.timestamp_us());
  if (!tracks.ok()) return tracks.status();
  for (const storage::TrackInfo& t : *tracks) SummaryToProto(t, out->add_tracks());
  return absl::OkStatus();
}

absl::Status TrackerServiceImpl::DoGetGallery(const v1::GetGalleryRequest& r,
                                              const std::string& caller_site,
                                              v1::GetGalleryResponse* out) const {
  absl::Status st = CheckStreamId(r.stream_id(), "stream_id");
  if (st.ok()) st = CheckTrackId(r.track_id());
  if (!st.ok()) return st;
  absl::StatusOr<storage::StreamInfo> s = StoredStream(r.stream_id(), caller_site);
  if (!s.ok()) return s.status();
  absl::Status known = CheckTrackKnown(*store_, {r.stream_id()}, r.track_id());
  if (!known.ok()) return known;
  absl::StatusOr<std::vector<storage::GalleryEntry>> entries =
      store_->GetGallery(r.stream_id(), r.track_id());
  if (!entries.ok()) return entries.status();
  for (const storage::GalleryEntry& e : *entries) {
    v1::GalleryEntry* g = out->add_entries();
    g->set_updated_at_us(e.updated_at_us);
    g->set_format_version(e.format_version);
    g->set_model(e.model);
  }
  return absl::OkStatus();
}

}  // namespace moana::server
