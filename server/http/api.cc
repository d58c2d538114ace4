#include "server/http/api.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <set>
#include <utility>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "nlohmann/json.hpp"
#include "core/tracker/online_calibration.h"
#include "server/http/embedded_files.h"
#include "server/http/track_math.h"
#include "storage/quoted_input.h"

namespace moana::http {
namespace {

// Keys keep the order they are written in, so responses read as documented.
using json = nlohmann::ordered_json;

constexpr int kDefaultSize = 100;
constexpr int kMaxSize = 1000;
constexpr int32_t kScanPageSize = 50'000;
constexpr int32_t kExportPageSize = 5'000;

// ---------------------------------------------------------------------------
// Responses.

ApiResponse JsonResponse(const json& body, int status = 200) {
  ApiResponse r;
  r.status = status;
  r.body = body.dump();
  return r;
}

ApiResponse Error(int status, const std::string& message) {
  json body;
  body["ok"] = false;
  body["error"] = message;
  body["status"] = status;
  return JsonResponse(body, status);
}

int HttpStatusOf(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kOutOfRange: return 400;
    case absl::StatusCode::kNotFound: return 404;
    case absl::StatusCode::kPermissionDenied: return 403;
    case absl::StatusCode::kUnauthenticated: return 401;
    case absl::StatusCode::kResourceExhausted:
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kFailedPrecondition: return 503;
    case absl::StatusCode::kDeadlineExceeded: return 504;
    default: return 500;
  }
}

ApiResponse Error(const absl::Status& st) {
  return Error(HttpStatusOf(st.code()), std::string(st.message()));
}

int64_t ToMillis(int64_t us) {
  // Floor, so that a millisecond time stamp never lies after the point.
  return us >= 0 ? us / 1000 : -((-us + 999) / 1000);
}

// ---------------------------------------------------------------------------
// Parameters. Every error names the parameter and the value.

const std::string* Param(const ApiRequest& r, const std::string& name) {
  auto it = r.params.find(name);
  return it == r.params.end() ? nullptr : &it->second;
}

absl::Status BadParam(const std::string& name, const std::string& value, const std::string& why) {
  return absl::InvalidArgumentError(absl::StrCat(name, "=", storage::QuoteInput(value), ": ", why));
}

// Unix seconds (with a fraction) or RFC 3339, as microseconds.
absl::StatusOr<std::optional<int64_t>> TimeParam(const ApiRequest& r, const std::string& name) {
  const std::string* v = Param(r, name);
  if (v == nullptr || v->empty()) return std::optional<int64_t>();
  double seconds = 0;
  if (absl::SimpleAtod(*v, &seconds)) {
    if (!std::isfinite(seconds) || std::fabs(seconds) > 9e12) {
      return BadParam(name, *v, "out of range");
    }
    return std::optional<int64_t>(std::llround(seconds * 1e6));
  }
  absl::Time t;
  std::string err;
  if (!absl::ParseTime(absl::RFC3339_full, *v, &t, &err)) {
    return BadParam(name, *v, "not unix seconds or an RFC 3339 time");
  }
  return std::optional<int64_t>(absl::ToUnixMicros(t));
}

absl::StatusOr<int64_t> IntParam(const ApiRequest& r, const std::string& name, int64_t def,
                                 int64_t lo, int64_t hi) {
  const std::string* v = Param(r, name);
  if (v == nullptr || v->empty()) return def;
  int64_t i = 0;
  if (!absl::SimpleAtoi(*v, &i)) return BadParam(name, *v, "not an integer");
  if (i < lo || i > hi) return BadParam(name, *v, absl::StrCat("must be in [", lo, ", ", hi, "]"));
  return i;
}

absl::StatusOr<double> DoubleParam(const ApiRequest& r, const std::string& name, double def,
                                   double lo, double hi) {
  const std::string* v = Param(r, name);
  if (v == nullptr || v->empty()) return def;
  double d = 0;
  if (!absl::SimpleAtod(*v, &d) || !std::isfinite(d)) return BadParam(name, *v, "not a number");
  if (d < lo || d > hi) return BadParam(name, *v, absl::StrCat("must be in [", lo, ", ", hi, "]"));
  return d;
}

absl::StatusOr<std::optional<storage::GroundRect>> BboxParam(const ApiRequest& r) {
  const std::string* v = Param(r, "bbox");
  if (v == nullptr || v->empty()) return std::optional<storage::GroundRect>();
  std::vector<std::string> parts = absl::StrSplit(*v, ',');
  double n[4];
  if (parts.size() != 4) return BadParam("bbox", *v, "must be xmin,ymin,xmax,ymax (metres)");
  for (int i = 0; i < 4; ++i) {
    if (!absl::SimpleAtod(parts[i], &n[i]) || !std::isfinite(n[i])) {
      return BadParam("bbox", *v, "must be four numbers xmin,ymin,xmax,ymax");
    }
  }
  if (n[0] > n[2] || n[1] > n[3]) return BadParam("bbox", *v, "needs xmin <= xmax and ymin <= ymax");
  return std::optional<storage::GroundRect>(storage::GroundRect{n[0], n[1], n[2], n[3]});
}

absl::StatusOr<bool> ColumnsShape(const ApiRequest& r) {
  const std::string* v = Param(r, "_shape");
  if (v == nullptr || v->empty() || *v == "objects") return false;
  if (*v == "columns") return true;
  return BadParam("_shape", *v, "must be objects or columns");
}

// The time window of a request: [start, end) with open ends.
struct Window {
  int64_t start_us = INT64_MIN;
  int64_t end_us = INT64_MAX;
  bool bounded() const { return start_us != INT64_MIN || end_us != INT64_MAX; }
};

absl::StatusOr<Window> WindowParams(const ApiRequest& r) {
  Window w;
  absl::StatusOr<std::optional<int64_t>> start = TimeParam(r, "start");
  if (!start.ok()) return start.status();
  absl::StatusOr<std::optional<int64_t>> end = TimeParam(r, "end");
  if (!end.ok()) return end.status();
  if (start->has_value()) w.start_us = **start;
  if (end->has_value()) w.end_us = **end;
  if (w.start_us > w.end_us) {
    return absl::InvalidArgumentError(absl::StrCat("end=", storage::QuoteInput(*Param(r, "end")),
                                                   ": must not be before start"));
  }
  return w;
}

// ---------------------------------------------------------------------------
// Page tokens: opaque to clients (base64url of "<kind>|<key>"), checked to
// belong to the endpoint that issued them.

std::string MakeToken(const std::string& kind, const std::string& key) {
  return absl::WebSafeBase64Escape(absl::StrCat(kind, "|", key));
}

absl::StatusOr<std::string> ReadToken(const ApiRequest& r, const std::string& kind) {
  const std::string* v = Param(r, "_next");
  if (v == nullptr || v->empty()) return std::string();
  std::string raw;
  const std::string prefix = absl::StrCat(kind, "|");
  if (!absl::WebSafeBase64Unescape(*v, &raw) || raw.rfind(prefix, 0) != 0 ||
      raw.size() == prefix.size()) {
    return BadParam("_next", *v, "not a page token of this endpoint");
  }
  return raw.substr(prefix.size());
}

std::string UrlEncode(const std::string& s) {
  std::string out;
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~' || c == ':' || c == ',') {
      out.push_back(static_cast<char>(c));
    } else {
      absl::StrAppend(&out, absl::StrFormat("%%%02X", c));
    }
  }
  return out;
}

// The request's URL with `name` set to `value` (other parameters kept).
std::string UrlWith(const ApiRequest& r, const std::string& name, const std::string& value) {
  std::string url;
  auto host = r.headers.find("host");
  if (host != r.headers.end()) url = absl::StrCat("http://", host->second);
  absl::StrAppend(&url, r.path);
  char sep = '?';
  for (const auto& [k, v] : r.params) {
    if (k == name) continue;
    absl::StrAppend(&url, std::string(1, sep), UrlEncode(k), "=", UrlEncode(v));
    sep = '&';
  }
  absl::StrAppend(&url, std::string(1, sep), UrlEncode(name), "=", UrlEncode(value));
  return url;
}

// Rows as objects, or as one array per field (the keys of the first row).
void PutRows(std::vector<json> rows, bool columns, json* body) {
  if (!columns) {
    (*body)["rows"] = std::move(rows);
    return;
  }
  json cols = json::object();
  if (!rows.empty()) {
    for (auto it = rows.front().begin(); it != rows.front().end(); ++it) cols[it.key()] = json::array();
  }
  for (json& row : rows) {
    for (auto it = row.begin(); it != row.end(); ++it) cols[it.key()].push_back(std::move(it.value()));
  }
  (*body)["columns"] = std::move(cols);
}

// The list envelope: rows, count, next / next_url, and the Link header.
ApiResponse ListResponse(const ApiRequest& r, std::vector<json> rows, bool columns,
                         const std::string& next_token, json extra = json::object()) {
  json body;
  body["ok"] = true;
  for (auto it = extra.begin(); it != extra.end(); ++it) body[it.key()] = it.value();
  body["count"] = rows.size();
  PutRows(std::move(rows), columns, &body);
  ApiResponse resp;
  if (next_token.empty()) {
    body["next"] = nullptr;
    body["next_url"] = nullptr;
  } else {
    const std::string url = UrlWith(r, "_next", next_token);
    body["next"] = next_token;
    body["next_url"] = url;
    resp.headers.push_back({"Link", absl::StrCat("<", url, ">; rel=\"next\"")});
  }
  resp.body = body.dump();
  return resp;
}

// ---------------------------------------------------------------------------
// Store access.

// Where a stream's points are:
//   kGround  opened with a camera: every point on the ground, metres;
//   kImage   no camera, no self-calibration: every point is the image foot
//            point, pixels;
//   kMixed   no camera, self-calibrating (core::OnlineCalibrator): each
//            point is on the ground in metres when the tracker made it
//            with the adopted camera (PointRecord::metric, from the
//            adoption frame on), else the image foot point in pixels. Such
//            a stream's responses say the space of each point or segment.
enum class StreamSpace { kGround, kImage, kMixed };

StreamSpace SpaceOf(const storage::StreamInfo& s) {
  if (!s.calibration.empty()) return StreamSpace::kGround;
  return s.self_calibration.empty() ? StreamSpace::kImage : StreamSpace::kMixed;
}

constexpr char kGroundSpace[] = "ground_m";
constexpr char kImageSpace[] = "image_px";
constexpr char kMixedSpace[] = "mixed";

const char* SpaceName(StreamSpace space) {
  switch (space) {
    case StreamSpace::kGround: return kGroundSpace;
    case StreamSpace::kImage: return kImageSpace;
    case StreamSpace::kMixed: return kMixedSpace;
  }
  return kImageSpace;
}

// Puts a point in its view space: ground metres stay, the others become the
// image foot point (pixels). Afterwards p->metric says which it is.
void ToViewSpace(StreamSpace space, storage::PointRecord* p) {
  if (space == StreamSpace::kGround) p->metric = true;
  if (space == StreamSpace::kImage) p->metric = false;
  if (p->metric) return;
  p->ground_x_m = p->box.foot_x();
  p->ground_y_m = p->box.foot_y();
}

const char* PointSpaceName(const storage::PointRecord& p) {
  return p.metric ? kGroundSpace : kImageSpace;
}

// The runs of one space in `points` (already in view space), as
// [{"space", "from", "to"}] index ranges [from, to).
json SegmentsJson(absl::Span<const storage::PointRecord> points) {
  json out = json::array();
  size_t from = 0;
  for (size_t i = 1; i <= points.size(); ++i) {
    if (i == points.size() || points[i].metric != points[from].metric) {
      out.push_back({{"space", PointSpaceName(points[from])}, {"from", from}, {"to", i}});
      from = i;
    }
  }
  return out;
}

// ?space=ground_m|image_px: only the points in that space (a mixed stream's
// part; a whole stream of the other space gives none). Unset: every point.
absl::StatusOr<std::optional<bool>> SpaceParam(const ApiRequest& r) {
  auto it = r.params.find("space");
  if (it == r.params.end() || it->second.empty()) return std::optional<bool>();
  if (it->second == kGroundSpace) return std::optional<bool>(true);
  if (it->second == kImageSpace) return std::optional<bool>(false);
  return absl::InvalidArgumentError(absl::StrCat(
      "space=", storage::QuoteInput(it->second), ": must be ground_m or image_px"));
}

// A number, or null when not finite (NaN: not computed).
json FiniteOrNull(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// The stream's online self-calibration (null when it has none): its state,
// the parameters with their SDs, and the camera ("moana-camera v1" text, a
// 3x4 projection from ground metres to pixels), with which the viewer can put
// a 2D stream's image foot points on the ground in metres.
json SelfCalibrationJson(const std::string& text) {
  if (text.empty()) return nullptr;
  absl::StatusOr<core::SelfCalibrationStatus> s = core::ParseSelfCalibrationText(text);
  if (!s.ok()) return {{"state", "unreadable"}, {"reason", std::string(s.status().message())}};
  json j;
  j["state"] = core::SelfCalibrationStateName(s->state);
  j["attempts"] = s->attempts;
  j["frame_index"] = s->frame_index;
  j["poles"] = s->poles;
  j["lean_poles"] = s->lean_poles;
  j["focal_px"] = FiniteOrNull(s->focal_px);
  j["focal_sd_px"] = FiniteOrNull(s->focal_sd_px);
  j["tilt_deg"] = FiniteOrNull(s->tilt_deg);
  j["tilt_sd_deg"] = FiniteOrNull(s->tilt_sd_deg);
  j["roll_deg"] = FiniteOrNull(s->roll_deg);
  j["roll_sd_deg"] = FiniteOrNull(s->roll_sd_deg);
  j["camera_height_m"] = FiniteOrNull(s->camera_height_m);
  j["camera_height_sd_m"] = FiniteOrNull(s->camera_height_sd_m);
  j["focal_from_prior"] = s->focal_from_prior;
  j["camera"] = s->camera.empty() ? json(nullptr) : json(s->camera);
  j["reason"] = s->reason;
  return j;
}

// A self-calibrating stream's frame from which its points are on the
// ground: the adopted camera's frame (with freeze off, its last
// refinement's); null while it has no camera (collecting, refused, or
// dropped: then each point's space still says where it is).
json GroundFromFrame(const std::string& self_calibration) {
  absl::StatusOr<core::SelfCalibrationStatus> s = core::ParseSelfCalibrationText(self_calibration);
  if (!s.ok() || s->state != core::SelfCalibrationState::kAdopted) return nullptr;
  return s->frame_index;
}

json StreamJson(const storage::StreamInfo& s) {
  json j;
  j["id"] = s.stream_id;
  j["site"] = s.site;
  j["camera_id"] = s.camera_id;
  j["frame_rate_hz"] = s.frame_rate_hz;
  j["image_width"] = s.image_width;
  j["image_height"] = s.image_height;
  j["space"] = SpaceName(SpaceOf(s));
  j["opened_ms"] = ToMillis(s.opened_at_us);
  if (s.closed_at_us.has_value()) j["closed_ms"] = ToMillis(*s.closed_at_us);
  else j["closed_ms"] = nullptr;
  j["url"] = absl::StrCat("/api/v1/streams/", s.stream_id);
  j["tracks_url"] = absl::StrCat("/api/v1/tracks?stream=", UrlEncode(s.stream_id));
  j["self_calibration"] = SelfCalibrationJson(s.self_calibration);
  if (SpaceOf(s) == StreamSpace::kMixed) j["ground_from_frame"] = GroundFromFrame(s.self_calibration);
  return j;
}

std::string TrackKey(const std::string& stream_id, int64_t track_id) {
  return absl::StrCat(stream_id, ":", track_id);
}

// A track's summary as the API shows it, and the space of its points for a
// mixed stream's track (null otherwise: the stream's space says it).
struct ViewSummary {
  TrackSummary summary;
  const char* space = nullptr;
};

// Of points in view space. A mixed stream's track that has both kinds of
// points has its spatial figures (path length, mean speed, first, last,
// bbox) from its ground part only: pixels and metres do not add up.
ViewSummary SummarizeForView(StreamSpace space, const std::string& stream_id,
                             absl::Span<const storage::PointRecord> points) {
  ViewSummary v{Summarize(stream_id, points), nullptr};
  if (space != StreamSpace::kMixed) return v;
  std::vector<storage::PointRecord> ground;
  for (const storage::PointRecord& p : points) {
    if (p.metric) ground.push_back(p);
  }
  if (ground.empty()) {
    v.space = kImageSpace;
  } else if (ground.size() == points.size()) {
    v.space = kGroundSpace;
  } else {
    v.space = kMixedSpace;
    const TrackSummary g = Summarize(stream_id, ground);
    v.summary.path_length_m = g.path_length_m;
    v.summary.mean_speed_mps = g.mean_speed_mps;
    v.summary.first_x_m = g.first_x_m;
    v.summary.first_y_m = g.first_y_m;
    v.summary.last_x_m = g.last_x_m;
    v.summary.last_y_m = g.last_y_m;
    v.summary.min_x_m = g.min_x_m;
    v.summary.min_y_m = g.min_y_m;
    v.summary.max_x_m = g.max_x_m;
    v.summary.max_y_m = g.max_y_m;
  }
  return v;
}

TrackSummary SummaryOfExtent(const std::string& stream_id, int64_t track_id,
                             const storage::TrackExtent& e) {
  TrackSummary s;
  s.stream_id = stream_id;
  s.track_id = track_id;
  s.start_us = e.first_us;
  s.end_us = e.last_us;
  s.point_count = e.point_count;
  s.path_length_m = e.path_length;
  s.first_x_m = e.first_x;
  s.first_y_m = e.first_y;
  s.last_x_m = e.last_x;
  s.last_y_m = e.last_y;
  s.min_x_m = e.min_x;
  s.min_y_m = e.min_y;
  s.max_x_m = e.max_x;
  s.max_y_m = e.max_y;
  if (s.end_us > s.start_us) s.mean_speed_mps = s.path_length_m / s.duration_s();
  return s;
}

// SummarizeForView from the store's per-track summary instead of the
// points: the same figures (the store sums the steps in the same order).
ViewSummary ViewOfRecord(StreamSpace space, const std::string& stream_id,
                         const storage::TrackSummaryRecord& rec) {
  if (space == StreamSpace::kGround) {
    return {SummaryOfExtent(stream_id, rec.track_id, rec.ground), nullptr};
  }
  if (space == StreamSpace::kImage) {
    return {SummaryOfExtent(stream_id, rec.track_id, rec.image), nullptr};
  }
  if (!rec.metric.has_value()) {
    return {SummaryOfExtent(stream_id, rec.track_id, rec.image), kImageSpace};
  }
  if (rec.metric->point_count == rec.ground.point_count) {
    return {SummaryOfExtent(stream_id, rec.track_id, rec.ground), kGroundSpace};
  }
  // Both kinds: extent in time of every point, space of the ground part.
  ViewSummary v{SummaryOfExtent(stream_id, rec.track_id, *rec.metric), kMixedSpace};
  v.summary.start_us = rec.ground.first_us;
  v.summary.end_us = rec.ground.last_us;
  v.summary.point_count = rec.ground.point_count;
  return v;
}

json SummaryJson(const TrackSummary& s, const char* space = nullptr) {
  json j;
  j["id"] = TrackKey(s.stream_id, s.track_id);
  j["stream"] = s.stream_id;
  j["track_id"] = s.track_id;
  j["start_ms"] = ToMillis(s.start_us);
  j["end_ms"] = ToMillis(s.end_us);
  j["duration_s"] = s.duration_s();
  j["point_count"] = s.point_count;
  j["path_length_m"] = s.path_length_m;
  j["mean_speed_mps"] = s.mean_speed_mps;
  j["first"] = {s.first_x_m, s.first_y_m};
  j["last"] = {s.last_x_m, s.last_y_m};
  j["bbox"] = {s.min_x_m, s.min_y_m, s.max_x_m, s.max_y_m};
  if (space != nullptr) j["space"] = space;
  j["url"] = absl::StrCat("/api/v1/tracks/", TrackKey(s.stream_id, s.track_id));
  return j;
}

const char* StateName(storage::TrackState s) {
  switch (s) {
    case storage::TrackState::kActive: return "active";
    case storage::TrackState::kLost: return "lost";
    case storage::TrackState::kDeleted: return "deleted";
  }
  return "unknown";
}

// Point fields a client may pick with fields=.
const std::vector<std::string>& PointFields() {
  static const std::vector<std::string> kFields = {
      "t", "frame", "x", "y", "space", "conf", "interpolated", "left", "top", "width", "height"};
  return kFields;
}

// The default fields add "space" for a mixed stream.
absl::StatusOr<std::vector<std::string>> FieldsParam(const ApiRequest& r, bool mixed) {
  const std::string* v = Param(r, "fields");
  if (v == nullptr || v->empty()) {
    if (mixed) return std::vector<std::string>{"t", "frame", "x", "y", "space", "conf"};
    return std::vector<std::string>{"t", "frame", "x", "y", "conf"};
  }
  std::vector<std::string> out;
  for (absl::string_view f : absl::StrSplit(*v, ',')) {
    const std::string name(f);
    if (std::find(PointFields().begin(), PointFields().end(), name) == PointFields().end()) {
      return BadParam("fields", *v,
                      absl::StrCat("unknown field ", storage::QuoteInput(name), " (known: ",
                                   absl::StrJoin(PointFields(), ","), ")"));
    }
    out.push_back(name);
  }
  return out;
}

json PointJson(const storage::PointRecord& p, const std::vector<std::string>& fields) {
  json j;
  for (const std::string& f : fields) {
    if (f == "t") j["t"] = ToMillis(p.timestamp_us);
    else if (f == "frame") j["frame"] = p.frame_index;
    else if (f == "x") j["x"] = p.ground_x_m;
    else if (f == "y") j["y"] = p.ground_y_m;
    else if (f == "space") j["space"] = PointSpaceName(p);
    else if (f == "conf") j["conf"] = p.confidence;
    else if (f == "interpolated") j["interpolated"] = p.interpolated;
    else if (f == "left") j["left"] = p.box.left;
    else if (f == "top") j["top"] = p.box.top;
    else if (f == "width") j["width"] = p.box.width;
    else if (f == "height") j["height"] = p.box.height;
  }
  return j;
}

json UpdateJson(const FrameUpdate& u) {
  json j;
  j["seq"] = u.seq;
  j["stream"] = u.stream_id;
  j["kind"] = u.kind;
  j["frame"] = u.frame_index;
  j["t_ms"] = ToMillis(u.timestamp_us);
  if (!u.space.empty()) j["space"] = u.space;
  json points = json::array();
  for (const LivePoint& p : u.points) {
    points.push_back({{"track_id", p.track_id}, {"frame", p.frame_index},
                      {"t_ms", ToMillis(p.timestamp_us)}, {"x", p.x_m}, {"y", p.y_m},
                      {"conf", p.confidence}, {"interpolated", p.interpolated}});
  }
  j["points"] = std::move(points);
  json events = json::array();
  for (const LiveEvent& e : u.events) {
    events.push_back({{"track_id", e.track_id}, {"type", e.type}, {"t_ms", ToMillis(e.timestamp_us)}});
  }
  j["events"] = std::move(events);
  return j;
}

// Points of one (stream, track), in time order.
struct TrackRun {
  std::string stream_id;
  int stream_index = 0;  // position in the request's stream list (creation order)
  int64_t track_id = 0;
  std::vector<storage::PointRecord> points;
};

class StoreReader {
 public:
  StoreReader(storage::TrackStore* store, const ApiRequest& r, const ApiOptions& options)
      : store_(store), request_(r), options_(options),
        deadline_(absl::Now() + options.query_time_limit) {}

  // The streams the request may see: the one of ?stream= (404 when unknown
  // or of another site), else every stream of the scope.
  absl::StatusOr<std::vector<storage::StreamInfo>> Streams() {
    const std::string* id = Param(request_, "stream");
    if (id != nullptr && !id->empty()) {
      absl::StatusOr<storage::StreamInfo> s = OneStream(*id);
      if (!s.ok()) return s.status();
      return std::vector<storage::StreamInfo>{*std::move(s)};
    }
    return store_->ListStreams(request_.site_scope);
  }

  absl::StatusOr<storage::StreamInfo> OneStream(const std::string& id) {
    absl::StatusOr<storage::StreamInfo> s = store_->GetStream(id);
    if (!s.ok() && s.status().code() == absl::StatusCode::kNotFound) {
      return absl::NotFoundError(absl::StrCat("stream ", storage::QuoteInput(id), ": no such stream"));
    }
    if (s.ok() && !request_.site_scope.empty() && s->site != request_.site_scope) {
      return absl::NotFoundError(absl::StrCat("stream ", storage::QuoteInput(id), ": no such stream"));
    }
    return s;
  }

  // Every point of `streams` in the window (and rect), grouped by track,
  // ordered by (stream position, track id). Refuses windows holding more
  // than max_scan_points points in all (400 naming start/end).
  // With `only_metric` set, only the points whose view space is ground
  // metres (true) or image pixels (false) are kept (?space=). Each point
  // comes in view space (ToViewSpace).
  absl::StatusOr<std::vector<TrackRun>> ScanTracks(
      const std::vector<storage::StreamInfo>& streams, const Window& w,
      const std::optional<storage::GroundRect>& rect,
      std::optional<bool> only_metric = std::nullopt) {
    std::map<std::pair<int, int64_t>, TrackRun> by_track;
    for (size_t i = 0; i < streams.size(); ++i) {
      const StreamSpace space = SpaceOf(streams[i]);
      const bool ground = space == StreamSpace::kGround;
      if (only_metric.has_value() && space != StreamSpace::kMixed &&
          *only_metric != ground) {
        continue;
      }
      storage::PointQuery q;
      q.stream_ids = {streams[i].stream_id};
      q.start_us = w.start_us;
      q.end_us = w.end_us;
      // The rectangle is in the stream's own space; only ground streams
      // store it in the columns the store filters on.
      if (ground) q.rect = rect;
      q.page_size = kScanPageSize;
      do {
        absl::StatusOr<storage::PointPage> page = store_->QueryPoints(q);
        if (!page.ok()) return page.status();
        scanned_ += static_cast<int64_t>(page->points.size());
        if (scanned_ > options_.max_scan_points) {
          return absl::InvalidArgumentError(absl::StrCat(
              "start/end: the window holds more than ", options_.max_scan_points,
              " points; give a narrower start and end (or stream=)"));
        }
        if (absl::Now() > deadline_) {
          return absl::DeadlineExceededError(absl::StrCat(
              "start/end: reading the window took longer than ",
              absl::FormatDuration(options_.query_time_limit),
              "; give a narrower start and end (or stream=)"));
        }
        for (storage::StoredPoint& sp : page->points) {
          ToViewSpace(space, &sp.point);
          if (only_metric.has_value() && sp.point.metric != *only_metric) continue;
          if (!ground && rect.has_value() &&
              (sp.point.ground_x_m < rect->min_x_m || sp.point.ground_x_m > rect->max_x_m ||
               sp.point.ground_y_m < rect->min_y_m || sp.point.ground_y_m > rect->max_y_m)) {
            continue;
          }
          TrackRun& t = by_track[{static_cast<int>(i), sp.point.track_id}];
          if (t.points.empty()) {
            t.stream_id = streams[i].stream_id;
            t.stream_index = static_cast<int>(i);
            t.track_id = sp.point.track_id;
          }
          t.points.push_back(sp.point);
        }
        q.page_token = page->next_page_token;
      } while (!q.page_token.empty());
    }
    std::vector<TrackRun> out;
    out.reserve(by_track.size());
    for (auto& [key, t] : by_track) out.push_back(std::move(t));
    return out;
  }

  // Every point of the streams in the window, flat, in store order.
  absl::StatusOr<std::vector<storage::StoredPoint>> ScanPoints(
      const std::vector<storage::StreamInfo>& streams, const Window& w,
      std::optional<bool> only_metric = std::nullopt) {
    absl::StatusOr<std::vector<TrackRun>> tracks = ScanTracks(streams, w, std::nullopt, only_metric);
    if (!tracks.ok()) return tracks.status();
    std::vector<storage::StoredPoint> out;
    for (TrackRun& t : *tracks) {
      for (storage::PointRecord& p : t.points) out.push_back({t.stream_id, p});
    }
    return out;
  }

 private:
  storage::TrackStore* store_;
  const ApiRequest& request_;
  const ApiOptions& options_;
  const absl::Time deadline_;
  int64_t scanned_ = 0;
};

// Keyset paging over (stream position, track id): the rows after the
// token's key, at most `size`, and the token of the next page.
template <typename T, typename KeyOf>
absl::StatusOr<std::pair<std::vector<const T*>, std::string>> PageByTrack(
    const ApiRequest& r, const std::string& kind, const std::vector<T>& rows,
    const std::vector<storage::StreamInfo>& streams, int size, KeyOf key_of) {
  absl::StatusOr<std::string> token = ReadToken(r, kind);
  if (!token.ok()) return token.status();
  std::pair<int, int64_t> after = {-1, 0};
  if (!token->empty()) {
    const size_t tab = token->rfind('\t');
    int64_t track = 0;
    if (tab == std::string::npos || !absl::SimpleAtoi(token->substr(tab + 1), &track)) {
      return BadParam("_next", *Param(r, "_next"), "not a page token of this endpoint");
    }
    const std::string stream = token->substr(0, tab);
    int index = -1;
    for (size_t i = 0; i < streams.size(); ++i) {
      if (streams[i].stream_id == stream) index = static_cast<int>(i);
    }
    if (index < 0) {
      return BadParam("_next", *Param(r, "_next"), "its stream is not in this query");
    }
    after = {index, track};
  }
  std::vector<const T*> page;
  std::string next;
  for (const T& row : rows) {
    const std::pair<int, int64_t> key = key_of(row);
    if (key <= after) continue;
    if (static_cast<int>(page.size()) == size) {
      const T& last = *page.back();
      const auto last_key = key_of(last);
      next = MakeToken(kind, absl::StrCat(streams[last_key.first].stream_id, "\t", last_key.second));
      break;
    }
    page.push_back(&row);
  }
  return std::make_pair(std::move(page), std::move(next));
}

// "stream:track" (the track id after the last colon), or a bare track id
// with ?stream=.
absl::StatusOr<std::pair<std::string, int64_t>> ParseTrackId(const ApiRequest& r,
                                                             const std::string& id) {
  std::string stream;
  std::string track_text = id;
  const size_t colon = id.rfind(':');
  if (colon != std::string::npos) {
    stream = id.substr(0, colon);
    track_text = id.substr(colon + 1);
  } else if (const std::string* s = Param(r, "stream"); s != nullptr) {
    stream = *s;
  }
  int64_t track = 0;
  if (stream.empty() || !absl::SimpleAtoi(track_text, &track) || track <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "id ", storage::QuoteInput(id), ": must be <stream>:<track id> (or a track id with stream=)"));
  }
  return std::make_pair(stream, track);
}

}  // namespace

// ---------------------------------------------------------------------------

Api::Api(ApiOptions options, storage::TrackStore* store, UpdateHub* hub,
         std::function<std::string()> render_metrics)
    : options_(std::move(options)),
      store_(store),
      hub_(hub),
      render_metrics_(std::move(render_metrics)),
      streaming_clients_(std::make_shared<std::atomic<int>>(0)) {
  const std::string id = "([^/]+)";
  auto add = [this](const std::string& regex, const std::string& path, Handler h) {
    routes_.push_back({std::regex(regex), path, h});
  };
  add("/api/v1/health", "/api/v1/health", &Api::Health);
  add("/api/v1/site", "/api/v1/site", &Api::Site);
  add("/api/v1/streams", "/api/v1/streams", &Api::Streams);
  add("/api/v1/streams/" + id, "/api/v1/streams/{id}", &Api::Stream);
  add("/api/v1/tracks", "/api/v1/tracks", &Api::Tracks);
  add("/api/v1/tracks/" + id, "/api/v1/tracks/{id}", &Api::Track);
  add("/api/v1/tracks/" + id + "/points", "/api/v1/tracks/{id}/points", &Api::TrackPoints);
  add("/api/v1/trajectories", "/api/v1/trajectories", &Api::Trajectories);
  add("/api/v1/snapshot", "/api/v1/snapshot", &Api::Snapshot);
  add("/api/v1/stats/occupancy", "/api/v1/stats/occupancy", &Api::Occupancy);
  add("/api/v1/stats/heatmap", "/api/v1/stats/heatmap", &Api::HeatmapStats);
  add("/api/v1/stats/quality", "/api/v1/stats/quality", &Api::Quality);
  add("/api/v1/export/tracks\\.ndjson", "/api/v1/export/tracks.ndjson", &Api::ExportNdjson);
  add("/api/v1/export/tracks\\.csv", "/api/v1/export/tracks.csv", &Api::ExportCsv);
  add("/api/v1/export/mot\\.txt", "/api/v1/export/mot.txt", &Api::ExportMot);
  add("/api/v1/events", "/api/v1/events", &Api::Events);
  add("/api/v1/updates", "/api/v1/updates", &Api::Updates);
  add("/api/v1/openapi\\.json", "/api/v1/openapi.json", &Api::OpenApi);
  add("/metrics", "/metrics", &Api::Metrics);
}

std::vector<std::string> Api::RoutePaths() const {
  std::vector<std::string> out;
  for (const Route& route : routes_) out.push_back(route.openapi_path);
  return out;
}

ApiResponse Api::Handle(ApiRequest request) const {
  for (const Route& route : routes_) {
    std::smatch m;
    if (!std::regex_match(request.path, m, route.pattern)) continue;
    if (request.method != "GET" && request.method != "HEAD") {
      ApiResponse r = Error(405, absl::StrCat("method ", request.method, ": the API is read-only "
                                              "(GET only)"));
      r.headers.push_back({"Allow", "GET, HEAD"});
      return r;
    }
    for (size_t i = 1; i < m.size(); ++i) request.matches.push_back(m[i].str());
    const bool needs_store = route.handler != &Api::Health && route.handler != &Api::Site &&
                             route.handler != &Api::Events && route.handler != &Api::Updates &&
                             route.handler != &Api::Metrics && route.handler != &Api::OpenApi;
    if (needs_store && store_ == nullptr) {
      return Error(503, "this server has no trajectory database (--db): nothing to query");
    }
    try {
      return (this->*route.handler)(request);
    } catch (const std::exception& e) {
      // nlohmann::json throws on invalid UTF-8 in stored strings; a client
      // sees that as one failed request, never a dead worker thread.
      return Error(500, absl::StrCat("internal error: ", e.what()));
    }
  }
  return Error(404, absl::StrCat("path ", storage::QuoteInput(request.path), ": no such endpoint (see /api/v1/openapi.json)"));
}

ApiResponse Api::Health(const ApiRequest& r) const {
  json j;
  j["ok"] = true;
  j["status"] = "serving";
  json store;
  store["available"] = store_ != nullptr;
  if (store_ != nullptr) {
    const storage::StoreHealth h = store_->health();
    store["writer_ok"] = h.writer_status.ok();
    store["last_error"] = h.last_error.ok() ? json(nullptr) : json(std::string(h.last_error.message()));
    store["queued_points"] = h.queued_points;
    store["committed_points"] = h.committed_points;
    store["durable_through"] = h.durable_through;
  }
  j["store"] = std::move(store);
  json live;
  live["available"] = hub_ != nullptr;
  if (hub_ != nullptr) {
    live["last_seq"] = hub_->last_seq();
    live["buffer"] = hub_->capacity();
  }
  live["streaming_clients"] = streaming_clients_->load();
  live["max_streaming_clients"] = options_.max_streaming_clients;
  j["live"] = std::move(live);
  return JsonResponse(j);
}

ApiResponse Api::Site(const ApiRequest& r) const {
  json j;
  j["ok"] = true;
  j["site"] = r.site_scope.empty() ? options_.site : r.site_scope;
  j["version"] = "moana 0.1.0";
  j["api"] = "/api/v1";
  j["has_store"] = store_ != nullptr;
  j["live"] = hub_ != nullptr;
  if (store_ != nullptr) {
    absl::StatusOr<std::vector<storage::StreamInfo>> streams = store_->ListStreams(r.site_scope);
    if (!streams.ok()) return Error(streams.status());
    j["stream_count"] = streams->size();
    // The time extent of the site's streams, for a viewer's first window.
    int64_t first = INT64_MAX, last = INT64_MIN;
    for (const storage::StreamInfo& s : *streams) {
      first = std::min(first, s.opened_at_us);
      last = std::max(last, s.closed_at_us.value_or(s.opened_at_us));
    }
    j["opened_ms"] = streams->empty() ? json(nullptr) : json(ToMillis(first));
    j["last_closed_ms"] = streams->empty() ? json(nullptr) : json(ToMillis(last));
  }
  return JsonResponse(j);
}

ApiResponse Api::Streams(const ApiRequest& r) const {
  absl::StatusOr<int64_t> size = IntParam(r, "_size", kDefaultSize, 1, kMaxSize);
  if (!size.ok()) return Error(size.status());
  absl::StatusOr<bool> columns = ColumnsShape(r);
  if (!columns.ok()) return Error(columns.status());
  absl::StatusOr<std::string> after = ReadToken(r, "streams");
  if (!after.ok()) return Error(after.status());
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = store_->ListStreams(r.site_scope);
  if (!streams.ok()) return Error(streams.status());
  size_t begin = 0;
  if (!after->empty()) {
    auto it = std::find_if(streams->begin(), streams->end(),
                           [&](const storage::StreamInfo& s) { return s.stream_id == *after; });
    if (it == streams->end()) return Error(BadParam("_next", *Param(r, "_next"), "unknown stream"));
    begin = static_cast<size_t>(it - streams->begin()) + 1;
  }
  std::vector<json> rows;
  std::string next;
  for (size_t i = begin; i < streams->size(); ++i) {
    if (static_cast<int64_t>(rows.size()) == *size) {
      next = MakeToken("streams", (*streams)[i - 1].stream_id);
      break;
    }
    rows.push_back(StreamJson((*streams)[i]));
  }
  return ListResponse(r, std::move(rows), *columns, next);
}

ApiResponse Api::Stream(const ApiRequest& r) const {
  StoreReader reader(store_, r, options_);
  absl::StatusOr<storage::StreamInfo> s = reader.OneStream(r.matches[0]);
  if (!s.ok()) return Error(s.status());
  json j;
  j["ok"] = true;
  json stream = StreamJson(*s);
  for (auto it = stream.begin(); it != stream.end(); ++it) j[it.key()] = it.value();
  absl::StatusOr<storage::SnapshotRecord> snap = store_->LatestSnapshot(s->stream_id);
  j["snapshot_frame"] = snap.ok() ? json(snap->last_frame_index) : json(nullptr);
  return JsonResponse(j);
}

ApiResponse Api::Tracks(const ApiRequest& r) const {
  absl::StatusOr<int64_t> size = IntParam(r, "_size", kDefaultSize, 1, kMaxSize);
  if (!size.ok()) return Error(size.status());
  absl::StatusOr<bool> columns = ColumnsShape(r);
  if (!columns.ok()) return Error(columns.status());
  absl::StatusOr<Window> w = WindowParams(r);
  if (!w.ok()) return Error(w.status());
  absl::StatusOr<std::optional<storage::GroundRect>> bbox = BboxParam(r);
  if (!bbox.ok()) return Error(bbox.status());
  absl::StatusOr<double> min_duration = DoubleParam(r, "min_duration_s", 0, 0, 1e9);
  if (!min_duration.ok()) return Error(min_duration.status());
  absl::StatusOr<std::optional<bool>> only_metric = SpaceParam(r);
  if (!only_metric.ok()) return Error(only_metric.status());

  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  std::vector<std::pair<ViewSummary, int>> selected;  // summary, stream position
  auto keep = [&](const TrackSummary& s) {
    return !(s.end_us < w->start_us || s.start_us >= w->end_us) &&
           s.duration_s() >= *min_duration;
  };
  auto inside = [&](const storage::PointRecord& p) {
    const storage::GroundRect& b = **bbox;
    return p.ground_x_m >= b.min_x_m && p.ground_x_m <= b.max_x_m && p.ground_y_m >= b.min_y_m &&
           p.ground_y_m <= b.max_y_m;
  };
  for (size_t i = 0; i < streams->size(); ++i) {
    const storage::StreamInfo& stream = (*streams)[i];
    const StreamSpace space = SpaceOf(stream);
    if (only_metric->has_value() && space != StreamSpace::kMixed &&
        **only_metric != (space == StreamSpace::kGround)) {
      continue;  // none of its points is in that space
    }
    // The store's per-track summaries, where it keeps them and they answer
    // exactly: not for a mixed stream's part (space=) or its box test,
    // whose points are in two spaces.
    const bool exact = options_.use_track_summaries &&
                       (space != StreamSpace::kMixed ||
                        (!only_metric->has_value() && !bbox->has_value()));
    absl::StatusOr<std::vector<storage::TrackSummaryRecord>> records =
        exact ? store_->TrackSummaries(stream.stream_id)
              : absl::UnimplementedError("not exact for this request");
    if (records.ok()) {
      for (const storage::TrackSummaryRecord& rec : *records) {
        ViewSummary v = ViewOfRecord(space, stream.stream_id, rec);
        if (!keep(v.summary)) continue;
        if (bbox->has_value()) {
          const storage::GroundRect& b = **bbox;
          const TrackSummary& s = v.summary;
          if (s.max_x_m < b.min_x_m || s.min_x_m > b.max_x_m || s.max_y_m < b.min_y_m ||
              s.min_y_m > b.max_y_m) {
            continue;  // no point inside
          }
          if (s.min_x_m < b.min_x_m || s.max_x_m > b.max_x_m || s.min_y_m < b.min_y_m ||
              s.max_y_m > b.max_y_m) {
            // Partly inside: is any point?
            absl::StatusOr<std::vector<storage::PointRecord>> points =
                store_->GetTrackPoints(stream.stream_id, rec.track_id);
            if (!points.ok()) return Error(points.status());
            bool any = false;
            for (storage::PointRecord& p : *points) {
              ToViewSpace(space, &p);
              if (inside(p)) {
                any = true;
                break;
              }
            }
            if (!any) continue;
          }
        }
        selected.push_back({std::move(v), static_cast<int>(i)});
      }
      continue;
    }
    if (records.status().code() != absl::StatusCode::kUnimplemented) {
      return Error(records.status());
    }
    // From the points: summaries are of whole tracks, so every point is
    // read; the window and the box then select tracks (overlap, any point
    // inside).
    absl::StatusOr<std::vector<TrackRun>> tracks =
        reader.ScanTracks({stream}, Window{}, std::nullopt, *only_metric);
    if (!tracks.ok()) return Error(tracks.status());
    for (const TrackRun& t : *tracks) {
      ViewSummary v = SummarizeForView(space, t.stream_id, t.points);
      if (!keep(v.summary)) continue;
      if (bbox->has_value() && !std::any_of(t.points.begin(), t.points.end(), inside)) continue;
      selected.push_back({std::move(v), static_cast<int>(i)});
    }
  }
  auto page = PageByTrack(r, "tracks", selected, *streams, static_cast<int>(*size),
                          [](const std::pair<ViewSummary, int>& s) {
                            return std::make_pair(s.second, s.first.summary.track_id);
                          });
  if (!page.ok()) return Error(page.status());
  std::vector<json> rows;
  for (const auto* s : page->first) rows.push_back(SummaryJson(s->first.summary, s->first.space));
  return ListResponse(r, std::move(rows), *columns, page->second,
                      json{{"total", selected.size()}});
}

ApiResponse Api::Track(const ApiRequest& r) const {
  absl::StatusOr<std::pair<std::string, int64_t>> id = ParseTrackId(r, r.matches[0]);
  if (!id.ok()) return Error(id.status());
  StoreReader reader(store_, r, options_);
  absl::StatusOr<storage::StreamInfo> stream = reader.OneStream(id->first);
  if (!stream.ok()) return Error(stream.status());
  absl::StatusOr<storage::TrackInfo> info = store_->GetTrack(id->first, id->second);
  if (!info.ok() && info.status().code() == absl::StatusCode::kNotFound) {
    return Error(404, absl::StrCat("track ", storage::QuoteInput(r.matches[0]), ": no such track"));
  }
  if (!info.ok()) return Error(info.status());
  absl::StatusOr<std::vector<storage::PointRecord>> points =
      store_->GetTrackPoints(id->first, id->second);
  if (!points.ok()) return Error(points.status());
  const StreamSpace space = SpaceOf(*stream);
  for (storage::PointRecord& p : *points) ToViewSpace(space, &p);
  json j;
  j["ok"] = true;
  if (!points->empty()) {
    const ViewSummary v = SummarizeForView(space, id->first, *points);
    json s = SummaryJson(v.summary, v.space);
    for (auto it = s.begin(); it != s.end(); ++it) j[it.key()] = it.value();
  } else {
    j["id"] = TrackKey(id->first, id->second);
    j["stream"] = id->first;
    j["track_id"] = id->second;
    j["point_count"] = 0;
  }
  j["state"] = StateName(info->state);
  j["first_seen_ms"] = ToMillis(info->first_seen_us);
  j["last_seen_ms"] = ToMillis(info->last_seen_us);
  if (space != StreamSpace::kMixed) {
    j["space"] = SpaceName(space);
  } else {
    if (points->empty()) j["space"] = kImageSpace;
    j["segments"] = SegmentsJson(*points);
  }
  j["points_url"] = absl::StrCat("/api/v1/tracks/", TrackKey(id->first, id->second), "/points");
  return JsonResponse(j);
}

ApiResponse Api::TrackPoints(const ApiRequest& r) const {
  absl::StatusOr<std::pair<std::string, int64_t>> id = ParseTrackId(r, r.matches[0]);
  if (!id.ok()) return Error(id.status());
  StoreReader reader(store_, r, options_);
  absl::StatusOr<storage::StreamInfo> stream = reader.OneStream(id->first);
  if (!stream.ok()) return Error(stream.status());
  const StreamSpace space = SpaceOf(*stream);
  absl::StatusOr<std::vector<std::string>> fields = FieldsParam(r, space == StreamSpace::kMixed);
  if (!fields.ok()) return Error(fields.status());
  absl::StatusOr<bool> columns = ColumnsShape(r);
  if (!columns.ok()) return Error(columns.status());
  absl::StatusOr<int64_t> max_points = IntParam(r, "max_points", 0, 2, 100'000);
  if (!max_points.ok()) return Error(max_points.status());
  absl::StatusOr<int64_t> size = IntParam(r, "_size", kDefaultSize, 1, kMaxSize);
  if (!size.ok()) return Error(size.status());
  absl::StatusOr<std::string> after = ReadToken(r, "points");
  if (!after.ok()) return Error(after.status());
  int64_t after_us = INT64_MIN;
  if (!after->empty() && !absl::SimpleAtoi(*after, &after_us)) {
    return Error(BadParam("_next", *Param(r, "_next"), "not a page token of this endpoint"));
  }

  absl::StatusOr<std::vector<storage::PointRecord>> points =
      store_->GetTrackPoints(id->first, id->second);
  if (!points.ok() && points.status().code() == absl::StatusCode::kNotFound) {
    return Error(404, absl::StrCat("track ", storage::QuoteInput(r.matches[0]), ": no such track"));
  }
  if (!points.ok()) return Error(points.status());
  for (storage::PointRecord& p : *points) ToViewSpace(space, &p);

  std::vector<json> rows;
  std::string next;
  json extra = {{"id", TrackKey(id->first, id->second)}, {"total", points->size()}};
  if (Param(r, "max_points") != nullptr && !Param(r, "max_points")->empty()) {
    // Decimated: the whole track in one response, no paging.
    for (const storage::PointRecord& p : Decimate(*points, static_cast<int>(*max_points))) {
      rows.push_back(PointJson(p, *fields));
    }
    extra["decimated"] = rows.size() < points->size();
  } else {
    for (const storage::PointRecord& p : *points) {
      if (p.timestamp_us <= after_us) continue;
      if (static_cast<int64_t>(rows.size()) == *size) {
        next = MakeToken("points", absl::StrCat(after_us));
        break;
      }
      rows.push_back(PointJson(p, *fields));
      after_us = p.timestamp_us;
    }
  }
  return ListResponse(r, std::move(rows), *columns, next, std::move(extra));
}

ApiResponse Api::Trajectories(const ApiRequest& r) const {
  absl::StatusOr<int64_t> size = IntParam(r, "_size", kDefaultSize, 1, kMaxSize);
  if (!size.ok()) return Error(size.status());
  absl::StatusOr<Window> w = WindowParams(r);
  if (!w.ok()) return Error(w.status());
  absl::StatusOr<std::optional<storage::GroundRect>> bbox = BboxParam(r);
  if (!bbox.ok()) return Error(bbox.status());
  absl::StatusOr<int64_t> max_points = IntParam(r, "max_points", 100, 2, 10'000);
  if (!max_points.ok()) return Error(max_points.status());
  absl::StatusOr<std::optional<bool>> only_metric = SpaceParam(r);
  if (!only_metric.ok()) return Error(only_metric.status());
  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  absl::StatusOr<std::vector<TrackRun>> tracks =
      reader.ScanTracks(*streams, *w, *bbox, *only_metric);
  if (!tracks.ok()) return Error(tracks.status());
  auto page = PageByTrack(r, "trajectories", *tracks, *streams, static_cast<int>(*size),
                          [](const TrackRun& t) { return std::make_pair(t.stream_index, t.track_id); });
  if (!page.ok()) return Error(page.status());
  std::vector<json> rows;
  for (const TrackRun* t : page->first) {
    json row;
    row["id"] = TrackKey(t->stream_id, t->track_id);
    row["stream"] = t->stream_id;
    row["track_id"] = t->track_id;
    row["point_count"] = t->points.size();
    const StreamSpace space = SpaceOf((*streams)[t->stream_index]);
    const ViewSummary s = SummarizeForView(space, t->stream_id, t->points);
    row["mean_speed_mps"] = s.summary.mean_speed_mps;
    if (s.space != nullptr) row["space"] = s.space;
    json ts = json::array(), xs = json::array(), ys = json::array();
    const std::vector<storage::PointRecord> kept =
        Decimate(t->points, static_cast<int>(*max_points));
    for (const storage::PointRecord& p : kept) {
      ts.push_back(ToMillis(p.timestamp_us));
      xs.push_back(p.ground_x_m);
      ys.push_back(p.ground_y_m);
    }
    row["t"] = std::move(ts);
    row["x"] = std::move(xs);
    row["y"] = std::move(ys);
    if (space == StreamSpace::kMixed) row["segments"] = SegmentsJson(kept);
    rows.push_back(std::move(row));
  }
  json extra = {{"total", tracks->size()}};
  if (w->start_us != INT64_MIN) extra["start_ms"] = ToMillis(w->start_us);
  if (w->end_us != INT64_MAX) extra["end_ms"] = ToMillis(w->end_us);
  return ListResponse(r, std::move(rows), /*columns=*/false, page->second, std::move(extra));
}

ApiResponse Api::Snapshot(const ApiRequest& r) const {
  absl::StatusOr<std::optional<int64_t>> t = TimeParam(r, "t");
  if (!t.ok()) return Error(t.status());
  if (!t->has_value()) return Error(400, "t: required (unix seconds or RFC 3339)");
  absl::StatusOr<double> gap_s =
      DoubleParam(r, "max_gap_s", options_.snapshot_max_gap_s, 0, 3600);
  if (!gap_s.ok()) return Error(gap_s.status());
  absl::StatusOr<bool> columns = ColumnsShape(r);
  if (!columns.ok()) return Error(columns.status());
  absl::StatusOr<std::optional<bool>> only_metric = SpaceParam(r);
  if (!only_metric.ok()) return Error(only_metric.status());
  const int64_t at = **t;
  const int64_t gap_us = static_cast<int64_t>(*gap_s * 1e6);
  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  // Only the points around the instant: a track with none within the gap
  // is not interpolated across it anyway.
  absl::StatusOr<std::vector<TrackRun>> tracks =
      reader.ScanTracks(*streams, Window{at - gap_us, at + gap_us + 1}, std::nullopt, *only_metric);
  if (!tracks.ok()) return Error(tracks.status());
  std::vector<json> rows;
  for (const TrackRun& tp : *tracks) {
    const bool mixed = SpaceOf((*streams)[tp.stream_index]) == StreamSpace::kMixed;
    // A mixed stream's track is interpolated within one space: that of its
    // last point at or before the instant (else its first point's).
    absl::Span<const storage::PointRecord> run = tp.points;
    std::vector<storage::PointRecord> same;
    if (mixed) {
      bool metric = tp.points.front().metric;
      for (const storage::PointRecord& q : tp.points) {
        if (q.timestamp_us <= at) metric = q.metric;
      }
      for (const storage::PointRecord& q : tp.points) {
        if (q.metric == metric) same.push_back(q);
      }
      run = same;
    }
    std::optional<Position> p = PositionAt(run, at, gap_us);
    if (!p.has_value()) continue;
    json row;
    row["id"] = TrackKey(tp.stream_id, tp.track_id);
    row["stream"] = tp.stream_id;
    row["track_id"] = tp.track_id;
    row["x"] = p->x_m;
    row["y"] = p->y_m;
    if (mixed) row["space"] = PointSpaceName(run.front());
    row["speed_mps"] = p->speed_mps;
    rows.push_back(std::move(row));
  }
  return ListResponse(r, std::move(rows), *columns, "", json{{"t_ms", ToMillis(at)}});
}

ApiResponse Api::Occupancy(const ApiRequest& r) const {
  absl::StatusOr<Window> w = WindowParams(r);
  if (!w.ok()) return Error(w.status());
  absl::StatusOr<double> bin_s = DoubleParam(r, "bin_s", 1, 0.001, 86400 * 366);
  if (!bin_s.ok()) return Error(bin_s.status());
  absl::StatusOr<bool> columns = ColumnsShape(r);
  if (!columns.ok()) return Error(columns.status());
  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  absl::StatusOr<std::vector<storage::StoredPoint>> points = reader.ScanPoints(*streams, *w);
  if (!points.ok()) return Error(points.status());
  int64_t start = w->start_us, end = w->end_us;
  if (start == INT64_MIN || end == INT64_MAX) {
    int64_t lo = INT64_MAX, hi = INT64_MIN;
    for (const storage::StoredPoint& p : *points) {
      lo = std::min(lo, p.point.timestamp_us);
      hi = std::max(hi, p.point.timestamp_us);
    }
    if (start == INT64_MIN) start = points->empty() ? 0 : lo;
    if (end == INT64_MAX) end = points->empty() ? start : hi + 1;
  }
  const int64_t bin_us = std::max<int64_t>(1, std::llround(*bin_s * 1e6));
  const int64_t bins = (end - start + bin_us - 1) / bin_us;
  if (bins > 100'000) {
    return Error(BadParam("bin_s", absl::StrCat(*bin_s), absl::StrCat("gives ", bins,
                          " bins for the window (at most 100000): give a larger bin_s")));
  }
  const std::vector<int64_t> counts =
      http::Occupancy(*points, start, bin_us, static_cast<int>(bins));
  std::vector<json> rows;
  for (size_t i = 0; i < counts.size(); ++i) {
    rows.push_back({{"t_ms", ToMillis(start + static_cast<int64_t>(i) * bin_us)}, {"tracks", counts[i]}});
  }
  return ListResponse(r, std::move(rows), *columns, "", json{{"bin_s", *bin_s}});
}

ApiResponse Api::Quality(const ApiRequest& r) const {
  absl::StatusOr<Window> w = WindowParams(r);
  if (!w.ok()) return Error(w.status());
  absl::StatusOr<int64_t> size = IntParam(r, "_size", kDefaultSize, 0, kMaxSize);
  if (!size.ok()) return Error(size.status());
  QualityOptions o;
  absl::StatusOr<int64_t> short_points = IntParam(r, "short_points", o.short_points, 1, 1'000'000);
  if (!short_points.ok()) return Error(short_points.status());
  o.short_points = *short_points;
  for (auto [name, field] : std::initializer_list<std::pair<const char*, double*>>{
           {"gap_s", &o.gap_s},
           {"max_speed_mps", &o.max_speed_mps},
           {"max_speed_heights", &o.max_speed_heights},
           {"switch_gap_s", &o.switch_gap_s},
           {"switch_dist_m", &o.switch_dist_m},
           {"switch_dist_heights", &o.switch_dist_heights}}) {
    absl::StatusOr<double> v = DoubleParam(r, name, *field, 0, 1e9);
    if (!v.ok()) return Error(v.status());
    *field = *v;
  }
  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  absl::StatusOr<std::vector<TrackRun>> runs = reader.ScanTracks(*streams, *w, std::nullopt);
  if (!runs.ok()) return Error(runs.status());
  std::vector<QualityTrack> tracks;
  int64_t points = 0;
  tracks.reserve(runs->size());
  for (const TrackRun& t : *runs) {
    tracks.push_back({t.stream_id, t.track_id, t.points});
    points += static_cast<int64_t>(t.points.size());
  }
  const QualityReport q = AssessQuality(tracks, o);
  const auto key = [](const QualityTrack* t) { return TrackKey(t->stream_id, t->track_id); };
  const auto space = [](bool metric) { return metric ? kGroundSpace : kImageSpace; };
  const auto list = [&](size_t count, auto&& row_of, size_t n) {
    json rows = json::array();
    for (size_t i = 0; i < n && static_cast<int64_t>(i) < *size; ++i) rows.push_back(row_of(i));
    return json{{"count", count}, {"rows", std::move(rows)}};
  };
  json j;
  j["ok"] = true;
  j["thresholds"] = {{"short_points", o.short_points},
                     {"gap_s", o.gap_s},
                     {"max_speed_mps", o.max_speed_mps},
                     {"max_speed_heights", o.max_speed_heights},
                     {"switch_gap_s", o.switch_gap_s},
                     {"switch_dist_m", o.switch_dist_m},
                     {"switch_dist_heights", o.switch_dist_heights}};
  j["tracks"] = tracks.size();
  j["points"] = points;
  j["short_tracks"] = list(q.short_tracks.size(), [&](size_t i) {
    const QualityTrack* t = q.short_tracks[i].track;
    return json{{"id", key(t)},
                {"point_count", t->points.size()},
                {"duration_s", (t->points.back().timestamp_us - t->points.front().timestamp_us) / 1e6}};
  }, q.short_tracks.size());
  std::set<const QualityTrack*> fragmented;
  for (const auto& f : q.fragments) fragmented.insert(f.track);
  j["fragments"] = list(q.fragments.size(), [&](size_t i) {
    const auto& f = q.fragments[i];
    return json{{"id", key(f.track)}, {"kind", f.kind}, {"from_ms", ToMillis(f.from_us)},
                {"to_ms", ToMillis(f.to_us)}, {"gap_s", (f.to_us - f.from_us) / 1e6}};
  }, q.fragments.size());
  j["fragments"]["tracks"] = fragmented.size();
  j["jumps"] = list(q.jumps.size(), [&](size_t i) {
    const auto& x = q.jumps[i];
    return json{{"id", key(x.track)}, {"from_ms", ToMillis(x.from_us)}, {"to_ms", ToMillis(x.to_us)},
                {"space", space(x.metric)}, {"distance", x.distance}, {"speed", x.speed},
                {"speed_unit", x.metric ? "m/s" : "box heights/s"}};
  }, q.jumps.size());
  j["id_switches"] = list(q.switches.size(), [&](size_t i) {
    const auto& x = q.switches[i];
    return json{{"ended", key(x.ended)}, {"started", key(x.started)}, {"space", space(x.metric)},
                {"gap_s", x.gap_s}, {"distance", x.distance},
                {"distance_unit", x.metric ? "m" : "box heights"}};
  }, q.switches.size());
  return JsonResponse(j);
}

ApiResponse Api::HeatmapStats(const ApiRequest& r) const {
  absl::StatusOr<Window> w = WindowParams(r);
  if (!w.ok()) return Error(w.status());
  absl::StatusOr<double> cell_m = DoubleParam(r, "cell_m", 0.5, 0.01, 1e6);
  if (!cell_m.ok()) return Error(cell_m.status());
  absl::StatusOr<std::optional<storage::GroundRect>> bbox = BboxParam(r);
  if (!bbox.ok()) return Error(bbox.status());
  absl::StatusOr<std::optional<bool>> only_metric = SpaceParam(r);
  if (!only_metric.ok()) return Error(only_metric.status());
  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  absl::StatusOr<std::vector<storage::StoredPoint>> points =
      reader.ScanPoints(*streams, *w, *only_metric);
  if (!points.ok()) return Error(points.status());
  storage::GroundRect rect{0, 0, 0, 0};
  if (bbox->has_value()) {
    rect = **bbox;
  } else if (!points->empty()) {
    rect = {INFINITY, INFINITY, -INFINITY, -INFINITY};
    for (const storage::StoredPoint& p : *points) {
      rect.min_x_m = std::min(rect.min_x_m, p.point.ground_x_m);
      rect.min_y_m = std::min(rect.min_y_m, p.point.ground_y_m);
      rect.max_x_m = std::max(rect.max_x_m, p.point.ground_x_m);
      rect.max_y_m = std::max(rect.max_y_m, p.point.ground_y_m);
    }
  }
  const double cells = std::ceil((rect.max_x_m - rect.min_x_m) / *cell_m + 1) *
                       std::ceil((rect.max_y_m - rect.min_y_m) / *cell_m + 1);
  if (cells > 1e6) {
    return Error(400, absl::StrCat("cell_m=", *cell_m, ": gives ", cells,
                                   " cells for the box (at most 1000000): give a larger cell_m"));
  }
  const Heatmap h = MakeHeatmap(*points, rect, *cell_m);
  json j;
  j["ok"] = true;
  j["bbox"] = {rect.min_x_m, rect.min_y_m, rect.max_x_m, rect.max_y_m};
  j["cell_m"] = *cell_m;
  j["cols"] = h.cols;
  j["rows"] = h.rows;
  j["max"] = h.counts.empty() ? 0 : *std::max_element(h.counts.begin(), h.counts.end());
  j["counts"] = h.counts;
  return JsonResponse(j);
}

ApiResponse Api::ExportNdjson(const ApiRequest& r) const { return Export(r, "ndjson"); }
ApiResponse Api::ExportCsv(const ApiRequest& r) const { return Export(r, "csv"); }
ApiResponse Api::ExportMot(const ApiRequest& r) const { return Export(r, "mot"); }

ApiResponse Api::Export(const ApiRequest& r, const std::string& format) const {
  absl::StatusOr<Window> w = WindowParams(r);
  if (!w.ok()) return Error(w.status());
  absl::StatusOr<std::optional<storage::GroundRect>> bbox = BboxParam(r);
  if (!bbox.ok()) return Error(bbox.status());
  absl::StatusOr<int64_t> track = IntParam(r, "track", 0, 1, INT64_MAX);
  if (!track.ok()) return Error(track.status());
  StoreReader reader(store_, r, options_);
  absl::StatusOr<std::vector<storage::StreamInfo>> streams = reader.Streams();
  if (!streams.ok()) return Error(streams.status());
  if ((format == "mot" || *track != 0) && streams->size() != 1) {
    return Error(400, absl::StrCat("stream: required for ",
                                   format == "mot" ? "mot.txt (one sequence per file)" : "track=",
                                   " when the site has ", streams->size(), " streams"));
  }
  // State of the streamed body: pages of the store, one at a time, so that
  // an export of any size holds one page in memory.
  struct State {
    storage::TrackStore* store;
    storage::PointQuery query;
    std::map<std::string, StreamSpace> space;
    bool any_mixed = false;  // csv: a space column
    std::string format;
    bool header_done = false;
    bool done = false;
  };
  auto state = std::make_shared<State>();
  state->store = store_;
  state->format = format;
  for (const storage::StreamInfo& s : *streams) {
    state->query.stream_ids.push_back(s.stream_id);
    state->space[s.stream_id] = SpaceOf(s);
    if (SpaceOf(s) == StreamSpace::kMixed) state->any_mixed = true;
  }
  state->query.start_us = w->start_us;
  state->query.end_us = w->end_us;
  state->query.rect = *bbox;
  if (*track != 0) state->query.track_id = *track;
  state->query.page_size = kExportPageSize;
  if (streams->empty()) state->done = true;

  // The first page now, so that a bad query gets a real status code.
  absl::StatusOr<storage::PointPage> first;
  if (!state->done) {
    first = store_->QueryPoints(state->query);
    if (!first.ok()) return Error(first.status());
  }
  auto pending = std::make_shared<std::optional<storage::PointPage>>();
  if (first.ok()) *pending = *std::move(first);

  ApiResponse resp;
  resp.content_type = format == "ndjson" ? "application/x-ndjson"
                      : format == "csv"  ? "text/csv; charset=utf-8"
                                         : "text/plain; charset=utf-8";
  const std::string filename = format == "mot" ? "mot.txt" : absl::StrCat("tracks.", format);
  resp.headers.push_back({"Content-Disposition", absl::StrCat("inline; filename=\"", filename, "\"")});
  resp.stream = [state, pending](std::string* chunk) {
    if (!state->header_done) {
      state->header_done = true;
      if (state->format == "csv") {
        absl::StrAppend(chunk, "stream,track_id,t_ms,frame,x,y,conf,interpolated,left,top,width,height",
                        state->any_mixed ? ",space\n" : "\n");
      }
    }
    if (state->done) return false;
    storage::PointPage page;
    if (pending->has_value()) {
      page = std::move(**pending);
      pending->reset();
    } else {
      absl::StatusOr<storage::PointPage> p = state->store->QueryPoints(state->query);
      if (!p.ok()) {
        // The status line is sent: say it in the body's own format.
        if (state->format == "ndjson") {
          absl::StrAppend(chunk, json{{"ok", false}, {"error", std::string(p.status().message())}}.dump(), "\n");
        } else {
          absl::StrAppend(chunk, "# error: ", p.status().message(), "\n");
        }
        state->done = true;
        return true;
      }
      page = *std::move(p);
    }
    for (storage::StoredPoint& sp : page.points) {
      const StreamSpace space = state->space[sp.stream_id];
      storage::PointRecord& p = sp.point;
      ToViewSpace(space, &p);
      const bool ground = p.metric;
      if (state->format == "mot") {
        absl::StrAppend(chunk, absl::StrFormat("%d,%d,%.2f,%.2f,%.2f,%.2f,%.4f,%.4f,%.4f,%.4f\n",
                                               p.frame_index, p.track_id, p.box.left, p.box.top,
                                               p.box.width, p.box.height, p.confidence,
                                               ground ? p.ground_x_m : -1.0,
                                               ground ? p.ground_y_m : -1.0, ground ? 0.0 : -1.0));
        continue;
      }
      if (state->format == "csv") {
        absl::StrAppend(chunk, sp.stream_id, ",", p.track_id, ",", ToMillis(p.timestamp_us), ",",
                        p.frame_index, ",", absl::StrFormat("%.4f,%.4f,%.4f", p.ground_x_m, p.ground_y_m,
                                                             p.confidence),
                        ",", p.interpolated ? 1 : 0, ",",
                        absl::StrFormat("%.2f,%.2f,%.2f,%.2f", p.box.left, p.box.top, p.box.width,
                                        p.box.height),
                        state->any_mixed ? absl::StrCat(",", PointSpaceName(p)) : "", "\n");
      } else {
        json j;
        j["stream"] = sp.stream_id;
        j["track_id"] = p.track_id;
        j["t_ms"] = ToMillis(p.timestamp_us);
        j["frame"] = p.frame_index;
        j["x"] = p.ground_x_m;
        j["y"] = p.ground_y_m;
        if (space == StreamSpace::kMixed) j["space"] = PointSpaceName(p);
        j["conf"] = p.confidence;
        j["interpolated"] = p.interpolated;
        j["box"] = {p.box.left, p.box.top, p.box.width, p.box.height};
        absl::StrAppend(chunk, j.dump(), "\n");
      }
    }
    state->query.page_token = page.next_page_token;
    if (state->query.page_token.empty()) state->done = true;
    return true;
  };
  return resp;
}

ApiResponse Api::Events(const ApiRequest& r) const {
  if (hub_ == nullptr) return Error(503, "live updates are off on this server");
  // The browser's EventSource resends the last id it saw as Last-Event-ID.
  std::string after_text;
  auto last_id = r.headers.find("last-event-id");
  std::string after_name = "after";
  if (last_id != r.headers.end() && !last_id->second.empty()) {
    after_text = last_id->second;
    after_name = "Last-Event-ID";
  } else if (const std::string* a = Param(r, "after"); a != nullptr) {
    after_text = *a;
  }
  int64_t after = -1;
  if (!after_text.empty() && (!absl::SimpleAtoi(after_text, &after) || after < 0)) {
    return Error(BadParam(after_name, after_text, "must be a sequence number >= 0"));
  }
  const std::string* stream_filter = Param(r, "stream");
  const std::string filter = stream_filter == nullptr ? "" : *stream_filter;
  if (after >= 0) {
    UpdateHub::Read probe = hub_->WaitAfter(after, absl::InfinitePast(), 1);
    if (probe.behind) {
      return Error(410, absl::StrCat(after_name, "=", after, ": older than the live buffer (",
                                     hub_->capacity(), " updates); re-read from the store, then "
                                     "follow from after=", probe.last_seq));
    }
  }
  if (streaming_clients_->fetch_add(1) >= options_.max_streaming_clients) {
    streaming_clients_->fetch_sub(1);
    ApiResponse busy = Error(503, absl::StrCat("events: ", options_.max_streaming_clients,
                                               " live clients already connected; retry later"));
    busy.headers.push_back({"Retry-After", "5"});
    return busy;
  }
  struct State {
    int64_t after;
    bool started = false;
    bool ended = false;
  };
  auto state = std::make_shared<State>();
  state->after = after < 0 ? hub_->last_seq() : after;
  ApiResponse resp;
  resp.content_type = "text/event-stream";
  resp.headers.push_back({"Cache-Control", "no-cache"});
  resp.headers.push_back({"X-Accel-Buffering", "no"});
  UpdateHub* hub = hub_;
  const absl::Duration heartbeat = options_.sse_heartbeat;
  const int capacity = hub_->capacity();
  resp.stream = [state, hub, heartbeat, filter, capacity](std::string* chunk) {
    if (state->ended) return false;
    if (!state->started) {
      state->started = true;
      // Sent at once, so that the client knows it is connected.
      absl::StrAppend(chunk, "retry: 2000\n: following after ", state->after, "\n\n");
      return true;
    }
    UpdateHub::Read rd = hub->WaitAfter(state->after, absl::Now() + heartbeat, 256);
    if (rd.behind) {
      absl::StrAppend(chunk, "event: behind\ndata: ",
                      json{{"after", state->after}, {"buffer", capacity}, {"last_seq", rd.last_seq}}.dump(),
                      "\n\n");
      state->ended = true;
      return true;
    }
    for (const FrameUpdate& u : rd.updates) {
      state->after = u.seq;
      if (!filter.empty() && u.stream_id != filter) continue;
      absl::StrAppend(chunk, "id: ", u.seq, "\ndata: ", UpdateJson(u).dump(), "\n\n");
    }
    if (rd.closed && rd.updates.empty()) {
      absl::StrAppend(chunk, "event: shutdown\ndata: {}\n\n");
      state->ended = true;
      return true;
    }
    if (chunk->empty()) absl::StrAppend(chunk, ": keepalive\n\n");
    return true;
  };
  auto counter = streaming_clients_;
  resp.on_done = [counter] { counter->fetch_sub(1); };
  return resp;
}

ApiResponse Api::Updates(const ApiRequest& r) const {
  if (hub_ == nullptr) return Error(503, "live updates are off on this server");
  absl::StatusOr<int64_t> after = IntParam(r, "after", -1, 0, INT64_MAX);
  if (!after.ok()) return Error(after.status());
  absl::StatusOr<double> wait_s = DoubleParam(r, "wait_s", 25, 0, 3600);
  if (!wait_s.ok()) return Error(wait_s.status());
  absl::StatusOr<int64_t> limit = IntParam(r, "_size", kMaxSize, 1, kMaxSize);
  if (!limit.ok()) return Error(limit.status());
  const std::string* filter = Param(r, "stream");
  if (streaming_clients_->fetch_add(1) >= options_.max_streaming_clients) {
    streaming_clients_->fetch_sub(1);
    ApiResponse busy = Error(503, absl::StrCat("updates: ", options_.max_streaming_clients,
                                               " live clients already waiting; retry later"));
    busy.headers.push_back({"Retry-After", "5"});
    return busy;
  }
  const double wait = std::min(*wait_s, options_.max_wait_s);
  UpdateHub::Read rd =
      hub_->WaitAfter(*after, absl::Now() + absl::Seconds(wait), static_cast<int>(*limit));
  streaming_clients_->fetch_sub(1);
  if (rd.behind) {
    return Error(410, absl::StrCat("after=", *after, ": older than the live buffer (",
                                   hub_->capacity(), " updates); re-read from the store, then "
                                   "follow from after=", rd.last_seq));
  }
  json j;
  j["ok"] = true;
  json updates = json::array();
  int64_t last = *after < 0 ? rd.last_seq : *after;
  for (const FrameUpdate& u : rd.updates) {
    last = u.seq;
    if (filter != nullptr && !filter->empty() && u.stream_id != *filter) continue;
    updates.push_back(UpdateJson(u));
  }
  j["count"] = updates.size();
  j["updates"] = std::move(updates);
  j["last_seq"] = last;
  j["closed"] = rd.closed;
  j["next_url"] = UrlWith(r, "after", absl::StrCat(last));
  return JsonResponse(j);
}

ApiResponse Api::Metrics(const ApiRequest& r) const {
  ApiResponse resp;
  resp.content_type = "text/plain; version=0.0.4; charset=utf-8";
  resp.body = render_metrics_ ? render_metrics_() : "";
  return resp;
}

ApiResponse Api::OpenApi(const ApiRequest& r) const {
  for (const EmbeddedFile& f : EmbeddedFiles()) {
    if (std::string(f.path) == "/openapi.json") {
      ApiResponse resp;
      resp.body.assign(reinterpret_cast<const char*>(f.data), f.size);
      return resp;
    }
  }
  return Error(500, "openapi.json is not embedded in this build");
}

}  // namespace moana::http
