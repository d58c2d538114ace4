#include "core/synth/synth.h"

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/progress.h"
#include "core/common/random.h"
#include "core/common/status_macros.h"
#include "core/synth/synth_world.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace moana::core {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------- validation

absl::Status CheckRange(const char* field, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SynthOptions.%s is %g: must be in [%g, %g]", field, value, lo, hi));
  }
  return absl::OkStatus();
}

// ------------------------------------------------------------------- presets

struct PresetEntry {
  const char* name;
  const char* description;
};

constexpr PresetEntry kPresets[] = {
    {"pets", "768x576 @ 7 fps, 795 frames, ~7 people, high camera (PETS09-S2L1-like)"},
    {"tud", "640x480 @ 25 fps, 179 frames, ~9 people, close low camera, many occlusions"},
    {"crowd", "1920x1080 @ 25 fps, 250 frames, ~40 people, groups and static occluders"},
    {"similar", "640x480 @ 10 fps, 150 frames, people in near-identical clothes crossing"},
    {"occlusion", "640x480 @ 10 fps, 200 frames, long occlusions behind wide pillars"},
    {"crossing", "640x480 @ 10 fps, 200 frames, ~7 people crossing who turn back while hidden"},
    {"ci", "320x240 @ 10 fps, 60 frames, 4 people: tiny and fast, for tests"},
    {"pets-prob", "pets scene, probability detector released at 0.5 (Faster R-CNN-like), more misses"},
    {"tud-margin", "tud scene, raw-margin detector (negatives allowed), per-person box bias"},
    {"grid", "640x480 @ 10 fps, 200 frames, ACF-like boxes snapped to a stride and scale grid"},
    {"pan", "640x480 @ 10 fps, 200 frames, camera sweeping +-20 deg, probability detector, no calib"},
    {"shake", "640x480 @ 25 fps, 200 frames, hand-held camera shaking ~3 px, no calib"},
    {"lowfps", "640x480 @ 5 fps, 100 frames, ~7 people: large steps between frames"},
    {"highfps", "640x480 @ 30 fps, 300 frames, ~6 people: small steps between frames"},
    {"small", "1920x1080 @ 25 fps, 100 frames, ~20 people 40-60 px tall, far high camera"},
    {"large", "1280x720 @ 25 fps, 100 frames, ~4 people 250+ px tall, close low camera"},
};

// The words of an enum's values, for flags and messages.
template <typename E>
struct Named {
  E value;
  const char* name;
};

constexpr Named<ScoreModel> kScoreModels[] = {{ScoreModel::kAcf, "acf"},
                                              {ScoreModel::kProbability, "probability"},
                                              {ScoreModel::kMargin, "margin"}};
constexpr Named<JitterStyle> kJitterStyles[] = {{JitterStyle::kGaussian, "gaussian"},
                                                {JitterStyle::kGrid, "grid"}};

// The value named `name` in `table`; INVALID_ARGUMENT listing the names.
template <typename E, size_t N>
absl::StatusOr<E> ParseNamed(const Named<E> (&table)[N], absl::string_view name,
                             absl::string_view what) {
  std::vector<std::string> names;
  for (const Named<E>& n : table) {
    if (name == n.name) return n.value;
    names.emplace_back(n.name);
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown ", what, " '", name, "': valid ", what,
                                                 "s are ", absl::StrJoin(names, ", ")));
}

template <typename E, size_t N>
const char* NameOf(const Named<E> (&table)[N], E value) {
  for (const Named<E>& n : table) {
    if (n.value == value) return n.name;
  }
  return "?";
}

// ----------------------------------------------------------------- simulator

// The walkers, occluders and detector of one sequence. Streams of random
// numbers are separate so that, e.g., the detector's draws do not change the
// motion.
class Simulator {
 public:
  explicit Simulator(const SynthOptions& o)
      : o_(o),
        camera_(MakeSynthCamera(o.width, o.height, o.camera_height_m, o.camera_tilt_deg,
                                o.camera_hfov_deg)),
        region_(o.CameraMoves() ? SweptRegion(o) : ComputeRegion(camera_, o.region_far_m)),
        motion_rng_(o.seed * 0x100000001b3ULL + 11),
        look_rng_(o.seed * 0x100000001b3ULL + 23),
        detector_rng_(o.seed * 0x100000001b3ULL + 37),
        scene_rng_(o.seed * 0x100000001b3ULL + 41),
        shake_rng_(o.seed * 0x100000001b3ULL + 67),
        dt_(1.0 / o.fps) {
    PlaceOccluders();
    int guard = 0;
    while (AliveCount() < o_.people && guard++ < 10 * o_.people + 10) {
      SpawnGroup(/*initial=*/true, o_.people - AliveCount());
    }
  }

  const SynthCamera& camera() const { return camera_; }

  // Points the camera as it is in frame `frame` (1-based; called for every
  // frame in order). A static camera is left untouched.
  void MoveCamera(int frame) {
    if (!o_.CameraMoves()) return;
    double yaw_deg = PanDeg(o_, (frame - 1) / o_.fps), tilt_deg = o_.camera_tilt_deg;
    if (o_.shake_px > 0) {
      // An AR(1) walk of the image offset: a hand-held camera's shake is
      // neither white nor a drift. kKeep sets the frame-to-frame correlation;
      // the scale keeps the stationary deviation at shake_px.
      constexpr double kKeep = 0.5;
      const double fresh = frame == 1 ? 1.0 : std::sqrt(1 - kKeep * kKeep);
      const double keep = frame == 1 ? 0.0 : kKeep;
      shake_px_[0] = keep * shake_px_[0] + fresh * o_.shake_px * Gaussian(shake_rng_);
      shake_px_[1] = keep * shake_px_[1] + fresh * o_.shake_px * Gaussian(shake_rng_);
      yaw_deg += std::atan(shake_px_[0] / camera_.focal_px) * 180 / kPi;
      tilt_deg += std::atan(shake_px_[1] / camera_.focal_px) * 180 / kPi;
    }
    camera_ = MakeSynthCamera(o_.width, o_.height, o_.camera_height_m, tilt_deg, o_.camera_hfov_deg,
                              yaw_deg);
  }
  const SynthRegion& region() const { return region_; }
  const std::vector<SynthOccluder>& occluders() const { return occluders_; }
  const std::vector<SynthPerson>& persons() const { return persons_; }

  // Advances the world by one frame.
  void Step() {
    for (size_t i = 0; i < persons_.size(); ++i) {
      SynthPerson& p = persons_[i];
      if (!p.alive) continue;
      if (p.leader >= 0 && !persons_[p.leader].alive) p.leader = -1;
      const Eigen::Vector2d before = p.pos;
      if (p.leader >= 0) {
        const SynthPerson& l = persons_[p.leader];
        const Eigen::Vector2d side(-std::sin(l.heading), std::cos(l.heading));
        p.heading = l.heading;
        p.pos = l.pos + side * p.group_offset_m;
      } else {
        Walk(p);
      }
      p.phase = std::fmod(p.phase + 2 * kPi * (p.pos - before).norm() / (0.8 * p.height_m),
                          2 * kPi);
      if (!region_.Contains(p.pos, 0.8)) p.alive = false;
    }
    const int deficit = o_.people - AliveCount();
    if (deficit > 0 && motion_rng_.Uniform() < 1 - std::exp(-dt_ * 0.6 * deficit)) {
      SpawnGroup(/*initial=*/false, deficit);
    }
  }

  // Ground truth of the current frame; also records each person's
  // visibility (turn_when_hidden reads it in the next Step).
  std::vector<SynthTruth> Truth(int frame) {
    std::vector<Item> items;
    const Box image{0, 0, static_cast<double>(o_.width), static_cast<double>(o_.height)};
    for (size_t i = 0; i < persons_.size(); ++i) {
      const SynthPerson& p = persons_[i];
      if (!p.alive) continue;
      const auto box = PersonBox(camera_, p);
      if (!box || IntersectionArea(*box, image) <= 0) continue;
      items.push_back({*box, PaintDepth(camera_, p.pos), static_cast<int>(i)});
    }
    std::vector<SynthTruth> out;
    for (const Item& it : items) {
      const SynthPerson& p = persons_[it.person];
      SynthTruth t;
      t.frame = frame;
      t.id = p.id;
      t.box = it.box;
      t.world_x = p.pos.x();
      t.world_y = p.pos.y();
      const Eigen::Vector3d fwd(std::cos(p.heading), std::sin(p.heading), 0);
      t.front_visible = fwd.dot(camera_.center - Eigen::Vector3d(p.pos.x(), p.pos.y(), 0)) > 0;
      t.visibility = Visibility(it.box, it.depth, items, it.person);
      persons_[it.person].visibility = t.visibility;
      out.push_back(t);
    }
    return out;
  }

  std::vector<SynthDetection> Detect(const std::vector<SynthTruth>& truth, int frame) {
    std::vector<SynthDetection> out;
    const double w = o_.width, h = o_.height;
    for (const SynthTruth& t : truth) {
      // Draw the same number of values for every row, detected or not, so a
      // row's fate does not shift the stream of the rows after it.
      const double u = detector_rng_.Uniform();
      const double n[5] = {Gaussian(detector_rng_), Gaussian(detector_rng_), Gaussian(detector_rng_),
                           Gaussian(detector_rng_), Gaussian(detector_rng_)};
      const double v = t.visibility;
      if (v < 0.2) continue;
      double p = o_.detector_recall * (v >= 0.6 ? 1.0 : 0.15 + 0.85 * (v - 0.2) / 0.4);
      if (t.box.height < 16) p *= 0.5;
      if (u >= p) continue;
      const double sigma = o_.box_jitter * t.box.height;
      double cx = t.box.center_x() + 0.5 * sigma * n[0];
      double foot = t.box.bottom() + 0.8 * sigma * n[1];
      double bh = t.box.height * std::max(0.5, 1 + 0.8 * o_.box_jitter * n[2]);
      double bw = t.box.width * std::max(0.5, 1 + o_.box_jitter * n[3]);
      if (o_.box_bias > 0) {
        const std::array<double, 4> b = Bias(t.id);
        cx += b[0] * t.box.height;
        foot += b[1] * t.box.height;
        bh *= std::max(0.5, 1 + b[2]);
        bw *= std::max(0.5, 1 + b[3]);
      }
      SynthDetection d;
      d.frame = frame;
      d.truth_id = t.id;
      d.box = o_.jitter_style == JitterStyle::kGrid ? SnapToGrid(cx, foot, bh, bw)
                                                    : Box{cx - 0.5 * bw, foot - bh, bw, bh};
      if (!ClipToImage(&d.box, w, h)) continue;
      d.score = TruePositiveScore(v, t.box.height, n[4]);
      if (d.score < o_.score_floor) continue;
      SetWorld(&d);
      out.push_back(d);
    }
    // False positives: Poisson count; most stand on the ground with a
    // plausible size, some are arbitrary person-shaped boxes.
    int count = 0;
    const double limit = std::exp(-o_.false_positives_per_frame);
    for (double prod = detector_rng_.Uniform(); prod > limit; prod *= detector_rng_.Uniform()) ++count;
    for (int k = 0; k < count; ++k) {
      SynthDetection d;
      d.frame = frame;
      const double kind = detector_rng_.Uniform();
      const double a = detector_rng_.Uniform(), b = detector_rng_.Uniform(),
                   c = detector_rng_.Uniform(), e = detector_rng_.Uniform();
      if (kind < 0.7) {
        const Eigen::Vector2d g(region_.x_min + a * (region_.x_max - region_.x_min),
                                region_.y_min + b * (region_.y_max - region_.y_min));
        const auto foot = camera_.Project(Eigen::Vector3d(g.x(), g.y(), 0));
        const auto head = camera_.Project(Eigen::Vector3d(g.x(), g.y(), 1.2 + c));
        if (!foot || !head) continue;
        const double bh = foot->y() - head->y();
        const double bw = bh * (0.3 + 0.2 * e);
        d.box = {foot->x() - 0.5 * bw, head->y(), bw, bh};
      } else {
        const double bh = h * (0.1 + 0.3 * c);
        const double bw = bh * (0.3 + 0.2 * e);
        d.box = {a * (w - bw), b * (h - bh), bw, bh};
      }
      if (d.box.height <= 0 || !ClipToImage(&d.box, w, h)) continue;
      d.score = FalsePositiveScore(detector_rng_.Uniform());
      if (d.score < o_.score_floor) continue;
      SetWorld(&d);
      out.push_back(d);
    }
    return out;
  }

 private:
  struct Item {
    Box box;
    double depth;
    int person;
  };

  int AliveCount() const {
    int n = 0;
    for (const SynthPerson& p : persons_) n += p.alive ? 1 : 0;
    return n;
  }

  bool InsideOccluder(const Eigen::Vector2d& q, double margin) const {
    for (const SynthOccluder& occ : occluders_) {
      if (std::abs(q.x() - occ.center.x()) < 0.5 * occ.size_m.x() + margin &&
          std::abs(q.y() - occ.center.y()) < 0.5 * occ.size_m.y() + margin) {
        return true;
      }
    }
    return false;
  }

  void PlaceOccluders() {
    const double span_x = region_.x_max - region_.x_min;
    const double span_y = region_.y_max - region_.y_min;
    auto place = [&](int count, const Eigen::Vector3d& size, double lo, double hi) {
      for (int i = 0; i < count; ++i) {
        // Spread over slots across the central 60 % of the width.
        const double slot = (i + 0.25 + 0.5 * scene_rng_.Uniform()) / count;
        SynthOccluder occ;
        occ.size_m = size;
        occ.center = Eigen::Vector2d(region_.x_min + span_x * (0.2 + 0.6 * slot),
                                     region_.y_min + span_y * (lo + (hi - lo) * scene_rng_.Uniform()));
        const double grey = 120 + 60 * scene_rng_.Uniform();
        occ.color = cv::Scalar(grey * 0.95, grey, grey * (1.0 + 0.1 * scene_rng_.Uniform()));
        occluders_.push_back(occ);
      }
    };
    place(o_.pillars, Eigen::Vector3d(o_.pillar_width_m, std::min(o_.pillar_width_m, 0.6), 3.0),
          0.3, 0.55);
    place(o_.crates, Eigen::Vector3d(1.2, 0.8, 1.0), 0.45, 0.8);
  }

  Eigen::Vector2d EdgePoint(int edge, double t) const {
    switch (edge) {
      case 0:  // left
        return {region_.x_min, region_.y_min + t * (region_.y_max - region_.y_min)};
      case 1:  // right
        return {region_.x_max, region_.y_min + t * (region_.y_max - region_.y_min)};
      case 2:  // near
        return {region_.x_min + t * (region_.x_max - region_.x_min), region_.y_min};
      default:  // far
        return {region_.x_min + t * (region_.x_max - region_.x_min), region_.y_max};
    }
  }

  // Pushes a goal point 1 m outside the region so walkers leave through it.
  Eigen::Vector2d Outside(int edge, const Eigen::Vector2d& q) const {
    static const Eigen::Vector2d kOut[4] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}};
    return q + kOut[edge] * 1.0;
  }

  void SpawnGroup(bool initial, int max_size) {
    Rng& r = motion_rng_;
    int size = r.Uniform() < o_.group_fraction ? 2 + static_cast<int>(r.Below(2)) : 1;
    size = std::max(1, std::min(size, max_size));
    const bool lateral = r.Uniform() < o_.lateral_fraction;
    Eigen::Vector2d start, goal;
    for (int attempt = 0; attempt < 8; ++attempt) {
      int goal_edge;
      if (lateral) {
        const int from = static_cast<int>(r.Below(2));
        goal_edge = 1 - from;
        const double t = 0.1 + 0.8 * r.Uniform();
        start = EdgePoint(from, t);
        goal = Outside(goal_edge, EdgePoint(goal_edge, std::clamp(t + 0.3 * (r.Uniform() - 0.5), 0.0, 1.0)));
      } else {
        const int from = static_cast<int>(r.Below(4));
        goal_edge = (from + 1 + static_cast<int>(r.Below(3))) % 4;
        start = EdgePoint(from, r.Uniform());
        goal = Outside(goal_edge, EdgePoint(goal_edge, r.Uniform()));
      }
      if (initial) {
        start = Eigen::Vector2d(region_.x_min + r.Uniform() * (region_.x_max - region_.x_min),
                                region_.y_min + r.Uniform() * (region_.y_max - region_.y_min));
      }
      if (!InsideOccluder(start, 0.8)) break;
    }
    const double heading = std::atan2(goal.y() - start.y(), goal.x() - start.x());
    const double speed = o_.speed_min_mps + r.Uniform() * (o_.speed_max_mps - o_.speed_min_mps);
    const double phase = 2 * kPi * r.Uniform();
    const int leader = static_cast<int>(persons_.size());
    for (int k = 0; k < size; ++k) {
      SynthPerson p;
      p.id = next_id_++;
      p.heading = heading;
      p.speed_mps = speed;
      p.goal = goal;
      p.phase = std::fmod(phase + 2.2 * k, 2 * kPi);
      p.height_m = 1.5 + 0.45 * std::clamp(0.5 + 0.28 * Gaussian(r), 0.0, 1.0);
      p.width_m = 0.45 + 0.15 * r.Uniform();
      p.leader = k == 0 ? -1 : leader;
      p.group_offset_m = k == 0 ? 0 : (k == 1 ? 0.7 : -0.7);
      const Eigen::Vector2d side(-std::sin(heading), std::cos(heading));
      p.pos = start + side * p.group_offset_m;
      p.look = RandomLook(look_rng_, o_.similar_clothes);
      persons_.push_back(p);
    }
  }

  void Walk(SynthPerson& p) {
    Rng& r = motion_rng_;
    if (o_.turn_when_hidden > 0) {  // no draws otherwise: other presets unchanged
      if (p.visibility > 0.8) p.turned_while_hidden = false;
      if (p.visibility < 0.5 && !p.turned_while_hidden &&
          r.Uniform() < 1 - std::exp(-o_.turn_when_hidden * dt_)) {
        const double h = p.heading + kPi + (r.Uniform() - 0.5) * (2 * kPi / 3);
        p.heading = std::remainder(h, 2 * kPi);
        p.goal = p.pos + 100.0 * Eigen::Vector2d(std::cos(h), std::sin(h));
        p.wander = 0;
        p.turned_while_hidden = true;
      }
    }
    p.wander = std::clamp(p.wander - p.wander * dt_ / 3.0 + 0.3 * std::sqrt(dt_) * Gaussian(r), -0.6, 0.6);
    double target = std::atan2(p.goal.y() - p.pos.y(), p.goal.x() - p.pos.x()) + p.wander;
    // Steer around occluders ahead.
    for (const SynthOccluder& occ : occluders_) {
      const Eigen::Vector2d dir(std::cos(p.heading), std::sin(p.heading));
      const Eigen::Vector2d ahead = p.pos + 1.3 * dir;
      if (std::abs(ahead.x() - occ.center.x()) < 0.5 * occ.size_m.x() + 0.45 &&
          std::abs(ahead.y() - occ.center.y()) < 0.5 * occ.size_m.y() + 0.45) {
        const Eigen::Vector2d to = occ.center - p.pos;
        const double cross = dir.x() * to.y() - dir.y() * to.x();
        target = p.heading + (cross > 0 ? -1.0 : 1.0);
        break;
      }
    }
    const double diff = std::remainder(target - p.heading, 2 * kPi);
    p.heading = std::remainder(p.heading + std::clamp(diff, -1.3 * dt_, 1.3 * dt_), 2 * kPi);
    p.pos += p.speed_mps * dt_ * Eigen::Vector2d(std::cos(p.heading), std::sin(p.heading));
  }

  // Unoccluded, in-image fraction of a person's box. Nearer people occlude
  // with the central 75 % of their box width (their body), occluders with
  // their outline.
  double Visibility(const Box& box, double depth, const std::vector<Item>& items, int self) const {
    const int x0 = std::max(0, static_cast<int>(std::floor(box.left)));
    const int y0 = std::max(0, static_cast<int>(std::floor(box.top)));
    const int x1 = std::min(o_.width, static_cast<int>(std::ceil(box.right())));
    const int y1 = std::min(o_.height, static_cast<int>(std::ceil(box.bottom())));
    if (x1 <= x0 || y1 <= y0) return 0;
    cv::Mat mask(y1 - y0, x1 - x0, CV_8U, cv::Scalar(1));
    const cv::Rect self_rect(x0, y0, x1 - x0, y1 - y0);
    for (const auto& other : items) {
      if (other.person == self || other.depth >= depth) continue;
      const double w = 0.75 * other.box.width;
      const cv::Rect r(static_cast<int>(std::lround(other.box.center_x() - 0.5 * w)),
                       static_cast<int>(std::lround(other.box.top)), static_cast<int>(std::lround(w)),
                       static_cast<int>(std::lround(other.box.height)));
      const cv::Rect hit = r & self_rect;
      if (!hit.empty()) mask(hit - self_rect.tl()).setTo(0);
    }
    for (const SynthOccluder& occ : occluders_) {
      if (PaintDepth(camera_, occ.center) >= depth) continue;
      const auto outline = OccluderOutline(camera_, occ);
      if (outline.empty()) continue;
      std::vector<cv::Point> pts;
      for (const auto& q : outline) {
        pts.emplace_back(static_cast<int>(std::lround(q.x - x0)), static_cast<int>(std::lround(q.y - y0)));
      }
      cv::fillConvexPoly(mask, pts, cv::Scalar(0));
    }
    const double total = std::max(1.0, box.area());
    return std::clamp(cv::countNonZero(mask) / total, 0.0, 1.0);
  }

  // Yaw of the pan (no shake) at time t_s, degrees.
  static double PanDeg(const SynthOptions& o, double t_s) {
    return o.pan_deg_per_s * t_s + o.pan_sweep_deg * std::sin(2 * kPi * t_s / o.pan_sweep_period_s);
  }

  // The region walkers use under a panning camera: the union of the regions
  // seen at the smallest, zero and largest yaw of the sequence (capped at 45
  // degrees either way), so people stay in view for much of the pan.
  static SynthRegion SweptRegion(const SynthOptions& o) {
    double lo = 0, hi = 0;
    for (int f = 0; f < o.frames; ++f) {
      const double yaw = PanDeg(o, f / o.fps);
      lo = std::min(lo, yaw);
      hi = std::max(hi, yaw);
    }
    SynthRegion region;
    bool first = true;
    for (const double yaw : {std::max(lo, -45.0), 0.0, std::min(hi, 45.0)}) {
      const SynthCamera cam = MakeSynthCamera(o.width, o.height, o.camera_height_m, o.camera_tilt_deg,
                                              o.camera_hfov_deg, yaw);
      const SynthRegion r = ComputeRegion(cam, o.region_far_m);
      if (first) {
        region = r;
        first = false;
      }
      region.x_min = std::min(region.x_min, r.x_min);
      region.x_max = std::max(region.x_max, r.x_max);
      region.y_min = std::min(region.y_min, r.y_min);
      region.y_max = std::max(region.y_max, r.y_max);
    }
    return region;
  }

  // The score of a true positive of visibility v (the ACF model's is the
  // original formula, unchanged). The other models also penalise boxes under
  // 50 px, as CNN detectors lose confidence on small people.
  double TruePositiveScore(double v, double box_h, double noise) const {
    const double vis = std::min(1.0, v);
    const double small = std::min(1.5, std::max(0.0, (50 - box_h) / 25));
    switch (o_.score_model) {
      case ScoreModel::kProbability:
        return 1 / (1 + std::exp(-(-0.6 + 4.2 * vis + 0.6 * noise - small)));
      case ScoreModel::kMargin:
        return -0.3 + 3.0 * vis + 0.45 * noise - 0.7 * small;
      case ScoreModel::kAcf:
        break;
    }
    return std::clamp(30 + 55 * vis + 10 * noise, 1.0, 100.0);
  }

  // The score of a false positive from a uniform draw u: skewed low, with a
  // tail into the true positives' range.
  double FalsePositiveScore(double u) const {
    switch (o_.score_model) {
      case ScoreModel::kProbability:
        return 0.25 + 0.6 * u * std::sqrt(u);
      case ScoreModel::kMargin:
        return -1.0 + 2.0 * u * std::sqrt(u);
      case ScoreModel::kAcf:
        break;
    }
    return std::clamp(5 + 50 * u * u, 1.0, 100.0);
  }

  // Person `id`'s lasting box bias (centre, foot, height, width; fractions
  // of the box height). Seeded from the id alone, so it costs no draws of the
  // detector stream and does not depend on who else was seen.
  std::array<double, 4> Bias(int id) const {
    Rng r((o_.seed * 0x100000001b3ULL + 71) ^ (static_cast<uint64_t>(id) * 0x9e3779b97f4a7c15ULL));
    std::array<double, 4> b;
    for (double& x : b) x = o_.box_bias * Gaussian(r);
    return b;
  }

  // Snaps a box (centre x, foot y, height, width) to a sliding-window
  // detector's grid: heights and widths to powers of grid_scale_step, left
  // and top to multiples of a stride proportional to the snapped height.
  Box SnapToGrid(double cx, double foot, double bh, double bw) const {
    const double log_step = std::log(o_.grid_scale_step);
    const double h = std::pow(o_.grid_scale_step, std::round(std::log(bh) / log_step));
    const double w = std::pow(o_.grid_scale_step, std::round(std::log(bw) / log_step));
    const double stride = o_.grid_stride_px * h / 100;
    const double left = stride * std::round((cx - 0.5 * w) / stride);
    const double top = stride * std::round((foot - h) / stride);
    return {left, top, w, h};
  }

  static bool ClipToImage(Box* b, double w, double h) {
    const double l = std::max(0.0, b->left), t = std::max(0.0, b->top);
    const double r = std::min(w, b->right()), bo = std::min(h, b->bottom());
    if (r - l < 4 || bo - t < 8) return false;
    *b = {l, t, r - l, bo - t};
    return true;
  }

  void SetWorld(SynthDetection* d) const {
    const auto g = camera_.GroundAt(Eigen::Vector2d(d->box.foot_x(), d->box.foot_y()));
    if (g && g->norm() < 1e4) {
      d->world_x = g->x();
      d->world_y = g->y();
    }
  }

  using Rng = common::Rng;
  SynthOptions o_;
  SynthCamera camera_;
  SynthRegion region_;
  Rng motion_rng_, look_rng_, detector_rng_, scene_rng_;
  Rng shake_rng_;  // drawn only when shake_px > 0
  double shake_px_[2] = {0, 0};  // current shake offset, x (yaw) and y (pitch), pixels
  double dt_;
  std::vector<SynthOccluder> occluders_;
  std::vector<SynthPerson> persons_;
  int next_id_ = 1;
};

// ------------------------------------------------------------------ renderer

class Renderer {
 public:
  Renderer(const SynthOptions& o, const Simulator& sim)
      : o_(o), fx_rng_(o.seed * 0x100000001b3ULL + 53) {
    if (!o.CameraMoves()) {  // a moving camera renders its background every frame
      background_ = RenderBackground(sim.camera(), sim.region(), o.seed);
      for (const SynthOccluder& occ : sim.occluders()) DrawOccluderShadow(sim.camera(), occ, background_);
    }
    phase_[0] = 2 * kPi * fx_rng_.Uniform();
    phase_[1] = 2 * kPi * fx_rng_.Uniform();
    if (o.noise_sigma > 0) {
      cv::RNG cv_rng(o.seed * 0x9e3779b97f4a7c15ULL + 5);
      // Big frames keep one noise pattern to bound memory (6 bytes a pixel each).
      noise_frames_ = static_cast<int64_t>(o.width) * o.height > 4'000'000 ? 1 : kNoiseFrames;
      for (int k = 0; k < noise_frames_; ++k) {
        cv::Mat n(o.height, o.width, CV_16SC3);
        cv_rng.fill(n, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(o.noise_sigma));
        cv::Mat pos = cv::max(n, 0), neg = cv::max(-n, 0);
        pos.convertTo(noise_pos_[k], CV_8UC3);
        neg.convertTo(noise_neg_[k], CV_8UC3);
      }
    }
  }

  // Renders the current state of `sim` as frame `frame` (1-based).
  const cv::Mat& Render(const Simulator& sim, int frame) {
    const SynthCamera& cam = sim.camera();
    if (o_.CameraMoves()) {
      // The scene is seen from a new direction every frame: render it again
      // through this frame's camera (shadows included).
      background_ = RenderWorldBackground(cam, sim.region(), o_.seed);
      for (const SynthOccluder& occ : sim.occluders()) DrawOccluderShadow(cam, occ, background_);
    }
    background_.copyTo(frame_);
    struct Drawable {
      double depth;
      int kind;  // 0 person, 1 occluder
      int index;
    };
    std::vector<Drawable> order;
    const Box image{-8, -8, o_.width + 16.0, o_.height + 16.0};
    const auto& persons = sim.persons();
    for (size_t i = 0; i < persons.size(); ++i) {
      if (!persons[i].alive) continue;
      const auto box = PersonBox(cam, persons[i]);
      if (!box || IntersectionArea(*box, image) <= 0) continue;
      DrawPersonShadow(cam, persons[i], frame_);
      order.push_back({PaintDepth(cam, persons[i].pos), 0, static_cast<int>(i)});
    }
    const auto& occ = sim.occluders();
    for (size_t i = 0; i < occ.size(); ++i) {
      order.push_back({PaintDepth(cam, occ[i].center), 1, static_cast<int>(i)});
    }
    std::stable_sort(order.begin(), order.end(),
                     [](const Drawable& a, const Drawable& b) { return a.depth > b.depth; });
    for (const Drawable& d : order) {
      if (d.kind == 0) {
        DrawPerson(cam, persons[d.index], frame_);
      } else {
        DrawOccluder(cam, occ[d.index], frame_);
      }
    }
    const double t = (frame - 1) / o_.fps;
    const double gain = 1 + o_.illumination_drift * (0.7 * std::sin(2 * kPi * t / 37 + phase_[0]) +
                                                     0.3 * std::sin(2 * kPi * t / 9 + phase_[1]));
    frame_.convertTo(frame_, -1, gain, 0);
    if (o_.motion_blur) cv::blur(frame_, frame_, cv::Size(3, 1));
    if (o_.noise_sigma > 0) {
      const int k = static_cast<int>(fx_rng_.Below(noise_frames_));
      cv::add(frame_, noise_pos_[k], frame_);
      cv::subtract(frame_, noise_neg_[k], frame_);
    }
    return frame_;
  }

 private:
  static constexpr int kNoiseFrames = 3;
  SynthOptions o_;
  int noise_frames_ = kNoiseFrames;
  common::Rng fx_rng_;
  double phase_[2] = {0, 0};
  cv::Mat background_, frame_;
  cv::Mat noise_pos_[kNoiseFrames], noise_neg_[kNoiseFrames];
};

// --------------------------------------------------------------------- files

absl::Status IoError(const std::string& what, const std::string& path, int err) {
  const std::string msg = absl::StrCat("cannot ", what, " ", path, ": ", std::strerror(err));
  if (err == EACCES || err == EPERM || err == EROFS) return absl::PermissionDeniedError(msg);
  return absl::InternalError(msg);
}

absl::Status WriteFile(const std::string& path, const void* data, size_t size) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return IoError("write", path, errno);
  const size_t written = size == 0 ? 0 : std::fwrite(data, 1, size, f);
  const int write_err = errno;
  if (written != size) {
    std::fclose(f);
    return IoError("write", path, write_err);
  }
  if (std::fclose(f) != 0) return IoError("write", path, errno);
  return absl::OkStatus();
}

absl::Status WriteText(const std::string& path, const std::string& text) {
  return WriteFile(path, text.data(), text.size());
}

std::string Num(double v) { return absl::StrFormat("%.10g", v); }

std::string CameraText(const SynthCamera& cam) {
  std::string s = "moana-camera v1\n";
  absl::StrAppend(&s, "image_size ", cam.width, " ", cam.height, "\nprojection\n");
  for (int r = 0; r < 3; ++r) {
    absl::StrAppend(&s, Num(cam.projection(r, 0)), " ", Num(cam.projection(r, 1)), " ",
                    Num(cam.projection(r, 2)), " ", Num(cam.projection(r, 3)), "\n");
  }
  return s;
}

std::string SeqInfoText(const SynthOptions& o) {
  return absl::StrCat("[Sequence]\nname=", o.name, "\nimDir=img1\nframeRate=", absl::StrFormat("%g", o.fps),
                      "\nseqLength=", o.frames, "\nimWidth=", o.width, "\nimHeight=", o.height,
                      "\nimExt=.jpg\n");
}

std::string Row(int frame, int id, const Box& b, double conf, double x, double y) {
  return absl::StrFormat("%d,%d,%.2f,%.2f,%.2f,%.2f,%.4f,%.4f,%.4f,%.4f\n", frame, id, b.left, b.top,
                         b.width, b.height, conf, x, y, -1.0);
}

absl::Status PrepareFolder(const std::string& out_dir, bool overwrite, bool with_calib) {
  std::error_code ec;
  const fs::path out(out_dir);
  if (fs::exists(out, ec)) {
    if (!fs::is_directory(out, ec)) {
      return absl::FailedPreconditionError(
          absl::StrCat("output folder ", out_dir, " exists and is not a folder"));
    }
    const bool empty = fs::is_empty(out, ec);
    if (ec) return IoError("read", out_dir, ec.value());
    if (!empty) {
      if (!overwrite) {
        return absl::FailedPreconditionError(absl::StrCat(
            "output folder ", out_dir, " is not empty; pass --overwrite (SynthOptions.overwrite) to replace it"));
      }
      for (const char* sub : {"img1", "gt", "det", "calib", "seqinfo.ini"}) {
        fs::remove_all(out / sub, ec);
        if (ec) return IoError("remove", (out / sub).string(), ec.value());
      }
    }
  }
  for (const char* sub : {"img1", "gt", "det", "calib"}) {
    if (!with_calib && std::strcmp(sub, "calib") == 0) continue;
    fs::create_directories(out / sub, ec);
    if (ec) return IoError("create folder", (out / sub).string(), ec.value());
  }
  return absl::OkStatus();
}

absl::Status Run(const SynthOptions& options, const std::string* out_dir, SynthSummary* summary) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  const bool render = out_dir != nullptr && options.write_images;
  if (out_dir != nullptr) {
    MOANA_RETURN_IF_ERROR(PrepareFolder(*out_dir, options.overwrite, !options.CameraMoves()));
  }
  Simulator sim(options);
  std::unique_ptr<Renderer> renderer;
  if (render) renderer = std::make_unique<Renderer>(options, sim);
  const std::vector<int> jpeg_params = {cv::IMWRITE_JPEG_QUALITY, options.jpeg_quality};
  std::unique_ptr<common::Progress> progress;
  if (options.show_progress) {
    progress = std::make_unique<common::Progress>(absl::StrCat("synth ", options.name), options.frames);
  }
  SynthSummary s;
  std::vector<uchar> jpeg;
  double render_s = 0;
  for (int frame = 1; frame <= options.frames; ++frame) {
    if (frame > 1) sim.Step();
    sim.MoveCamera(frame);
    std::vector<SynthTruth> truth = sim.Truth(frame);
    std::vector<SynthDetection> dets = sim.Detect(truth, frame);
    if (render) {
      const auto t0 = std::chrono::steady_clock::now();
      try {
        const cv::Mat& img = renderer->Render(sim, frame);
        if (!cv::imencode(".jpg", img, jpeg, jpeg_params)) {
          return absl::InternalError(absl::StrCat("cannot encode frame ", frame, " as JPEG"));
        }
      } catch (const cv::Exception& e) {
        return absl::InternalError(absl::StrCat("OpenCV failed on frame ", frame, ": ", e.what()));
      }
      const std::string path = absl::StrFormat("%s/img1/%06d.jpg", *out_dir, frame);
      MOANA_RETURN_IF_ERROR(WriteFile(path, jpeg.data(), jpeg.size()));
      render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    s.truth.insert(s.truth.end(), truth.begin(), truth.end());
    s.detections.insert(s.detections.end(), dets.begin(), dets.end());
    if (progress) progress->Advance();
  }
  if (progress) progress->Finish();
  s.frames = options.frames;
  std::vector<int> ids;
  for (const SynthTruth& t : s.truth) ids.push_back(t.id);
  std::sort(ids.begin(), ids.end());
  s.people = static_cast<int>(std::unique(ids.begin(), ids.end()) - ids.begin());
  s.render_seconds = render_s;
  if (out_dir != nullptr) {
    std::string gt, det;
    for (const SynthTruth& t : s.truth) absl::StrAppend(&gt, Row(t.frame, t.id, t.box, 1, t.world_x, t.world_y));
    // A moving camera's det.txt leaves out the world columns: a tracker that
    // fits one ground homography to them (moana track does when calib/ is
    // absent) would get a calibration that holds for no frame.
    const bool det_world = !options.CameraMoves();
    for (const SynthDetection& d : s.detections) {
      absl::StrAppend(&det, Row(d.frame, -1, d.box, d.score, det_world ? d.world_x : -1,
                                det_world ? d.world_y : -1));
    }
    MOANA_RETURN_IF_ERROR(WriteText(*out_dir + "/gt/gt.txt", gt));
    MOANA_RETURN_IF_ERROR(WriteText(*out_dir + "/det/det.txt", det));
    if (!options.CameraMoves()) {
      MOANA_RETURN_IF_ERROR(WriteText(*out_dir + "/calib/camera.txt", CameraText(sim.camera())));
    }
    MOANA_RETURN_IF_ERROR(WriteText(*out_dir + "/seqinfo.ini", SeqInfoText(options)));
  }
  if (summary != nullptr) *summary = std::move(s);
  return absl::OkStatus();
}

}  // namespace

absl::Status SynthOptions::Validate() const {
  if (name.empty() || name.find_first_of("\n\r=[]") != std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("SynthOptions.name is '", name, "': must be non-empty without newlines, '=' or brackets"));
  }
  MOANA_RETURN_IF_ERROR(CheckRange("width", width, 64, 8192));
  MOANA_RETURN_IF_ERROR(CheckRange("height", height, 64, 8192));
  if (!(fps > 0 && fps <= 240)) {
    return absl::InvalidArgumentError(absl::StrFormat("SynthOptions.fps is %g: must be in (0, 240]", fps));
  }
  MOANA_RETURN_IF_ERROR(CheckRange("frames", frames, 1, 1000000));
  MOANA_RETURN_IF_ERROR(CheckRange("people", people, 0, 1000));
  if (!(camera_height_m > 0.5 && camera_height_m <= 100)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SynthOptions.camera_height_m is %g: must be in (0.5, 100]", camera_height_m));
  }
  MOANA_RETURN_IF_ERROR(CheckRange("camera_tilt_deg", camera_tilt_deg, 5, 85));
  MOANA_RETURN_IF_ERROR(CheckRange("camera_hfov_deg", camera_hfov_deg, 10, 150));
  MOANA_RETURN_IF_ERROR(CheckRange("region_far_m", region_far_m, 2.0001, 1000));
  MOANA_RETURN_IF_ERROR(CheckRange("pillars", pillars, 0, 50));
  if (!(pillar_width_m > 0 && pillar_width_m <= 10)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SynthOptions.pillar_width_m is %g: must be in (0, 10]", pillar_width_m));
  }
  MOANA_RETURN_IF_ERROR(CheckRange("crates", crates, 0, 50));
  if (!(speed_min_mps > 0 && speed_min_mps <= 5)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SynthOptions.speed_min_mps is %g: must be in (0, 5]", speed_min_mps));
  }
  MOANA_RETURN_IF_ERROR(CheckRange("speed_max_mps", speed_max_mps, speed_min_mps, 5));
  MOANA_RETURN_IF_ERROR(CheckRange("group_fraction", group_fraction, 0, 1));
  MOANA_RETURN_IF_ERROR(CheckRange("lateral_fraction", lateral_fraction, 0, 1));
  MOANA_RETURN_IF_ERROR(CheckRange("turn_when_hidden", turn_when_hidden, 0, 100));
  MOANA_RETURN_IF_ERROR(CheckRange("illumination_drift", illumination_drift, 0, 0.5));
  MOANA_RETURN_IF_ERROR(CheckRange("noise_sigma", noise_sigma, 0, 50));
  MOANA_RETURN_IF_ERROR(CheckRange("jpeg_quality", jpeg_quality, 1, 100));
  MOANA_RETURN_IF_ERROR(CheckRange("detector_recall", detector_recall, 0, 1));
  MOANA_RETURN_IF_ERROR(CheckRange("false_positives_per_frame", false_positives_per_frame, 0, 50));
  MOANA_RETURN_IF_ERROR(CheckRange("box_jitter", box_jitter, 0, 0.5));
  double floor_lo = 0, floor_hi = 100;
  switch (score_model) {
    case ScoreModel::kAcf:
      break;
    case ScoreModel::kProbability:
      floor_hi = 1;
      break;
    case ScoreModel::kMargin:
      floor_lo = -5;
      floor_hi = 5;
      break;
    default:
      return absl::InvalidArgumentError(absl::StrCat("SynthOptions.score_model is ",
                                                     static_cast<int>(score_model),
                                                     ": not a ScoreModel"));
  }
  if (score_floor != -std::numeric_limits<double>::infinity() &&
      !(score_floor >= floor_lo && score_floor <= floor_hi)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "SynthOptions.score_floor is %g: must be -inf or in [%g, %g] for score_model %s", score_floor,
        floor_lo, floor_hi, ScoreModelName(score_model)));
  }
  if (jitter_style != JitterStyle::kGaussian && jitter_style != JitterStyle::kGrid) {
    return absl::InvalidArgumentError(absl::StrCat("SynthOptions.jitter_style is ",
                                                   static_cast<int>(jitter_style), ": not a JitterStyle"));
  }
  if (!(grid_scale_step > 1 && grid_scale_step <= 2)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("SynthOptions.grid_scale_step is %g: must be in (1, 2]", grid_scale_step));
  }
  MOANA_RETURN_IF_ERROR(CheckRange("grid_stride_px", grid_stride_px, 0.5, 32));
  MOANA_RETURN_IF_ERROR(CheckRange("box_bias", box_bias, 0, 0.3));
  MOANA_RETURN_IF_ERROR(CheckRange("pan_deg_per_s", pan_deg_per_s, -90, 90));
  MOANA_RETURN_IF_ERROR(CheckRange("pan_sweep_deg", pan_sweep_deg, 0, 90));
  MOANA_RETURN_IF_ERROR(CheckRange("pan_sweep_period_s", pan_sweep_period_s, 0.5, 3600));
  MOANA_RETURN_IF_ERROR(CheckRange("shake_px", shake_px, 0, 50));
  return absl::OkStatus();
}

absl::StatusOr<ScoreModel> ParseScoreModel(absl::string_view name) {
  return ParseNamed(kScoreModels, name, "score model");
}

const char* ScoreModelName(ScoreModel model) { return NameOf(kScoreModels, model); }

absl::StatusOr<JitterStyle> ParseJitterStyle(absl::string_view name) {
  return ParseNamed(kJitterStyles, name, "jitter style");
}

const char* JitterStyleName(JitterStyle style) { return NameOf(kJitterStyles, style); }

std::vector<std::string> SynthPresetNames() {
  std::vector<std::string> names;
  for (const PresetEntry& p : kPresets) names.emplace_back(p.name);
  return names;
}

std::string SynthPresetDescription(absl::string_view name) {
  for (const PresetEntry& p : kPresets) {
    if (name == p.name) return p.description;
  }
  return "";
}

absl::StatusOr<SynthOptions> SynthPreset(absl::string_view name) {
  SynthOptions o;
  if (name == "pets") {
    o.name = "SYNTH-PETS";
    o.width = 768;
    o.height = 576;
    o.fps = 7;
    o.frames = 795;
    o.people = 7;
    o.camera_height_m = 8.5;
    o.camera_tilt_deg = 33;
    o.camera_hfov_deg = 62;
    o.region_far_m = 28;
    o.pillars = 1;
    o.pillar_width_m = 0.35;
    o.crates = 1;
    o.group_fraction = 0.3;
    o.lateral_fraction = 0.3;
    o.false_positives_per_frame = 0.4;
  } else if (name == "tud") {
    o.name = "SYNTH-TUD";
    o.width = 640;
    o.height = 480;
    o.fps = 25;
    o.frames = 179;
    o.people = 9;
    o.camera_height_m = 2.5;
    o.camera_tilt_deg = 15;
    o.camera_hfov_deg = 65;
    o.region_far_m = 14;
    o.pillars = 0;
    o.group_fraction = 0.5;
    o.lateral_fraction = 0.8;
    o.false_positives_per_frame = 0.5;
  } else if (name == "crowd") {
    o.name = "SYNTH-CROWD";
    o.width = 1920;
    o.height = 1080;
    o.fps = 25;
    o.frames = 250;
    o.people = 40;
    o.camera_height_m = 12;
    o.camera_tilt_deg = 40;
    o.camera_hfov_deg = 70;
    o.region_far_m = 35;
    o.pillars = 2;
    o.crates = 2;
    o.group_fraction = 0.35;
    o.lateral_fraction = 0.3;
    o.false_positives_per_frame = 1.0;
  } else if (name == "similar") {
    o.name = "SYNTH-SIMILAR";
    o.width = 640;
    o.height = 480;
    o.fps = 10;
    o.frames = 150;
    o.people = 6;
    o.camera_height_m = 5;
    o.camera_tilt_deg = 28;
    o.region_far_m = 20;
    o.pillars = 0;
    o.group_fraction = 0.2;
    o.lateral_fraction = 0.9;
    o.similar_clothes = true;
  } else if (name == "occlusion") {
    o.name = "SYNTH-OCCLUSION";
    o.width = 640;
    o.height = 480;
    o.fps = 10;
    o.frames = 200;
    o.people = 5;
    o.camera_height_m = 5;
    o.camera_tilt_deg = 30;
    o.region_far_m = 18;
    o.pillars = 3;
    o.pillar_width_m = 1.3;
    o.group_fraction = 0.2;
    o.lateral_fraction = 0.85;
  } else if (name == "crossing") {
    // Distinct clothes, paths that cross in front of each other, and people
    // who turn back while hidden behind another: the case where motion alone
    // swaps identities and appearance (cross-matching) should not.
    o.name = "SYNTH-CROSSING";
    o.width = 640;
    o.height = 480;
    o.fps = 10;
    o.frames = 200;
    o.people = 7;
    o.camera_height_m = 4;
    o.camera_tilt_deg = 20;
    o.region_far_m = 16;
    o.pillars = 0;
    o.group_fraction = 0;
    o.lateral_fraction = 0.9;
    o.turn_when_hidden = 3;
  } else if (name == "ci") {
    o.name = "SYNTH-CI";
    o.width = 320;
    o.height = 240;
    o.fps = 10;
    o.frames = 60;
    o.people = 4;
    o.camera_height_m = 4.5;
    o.camera_tilt_deg = 30;
    o.region_far_m = 16;
    o.pillars = 1;
    o.pillar_width_m = 0.6;
    o.group_fraction = 0.3;
    o.false_positives_per_frame = 0.2;
  } else if (name == "pets-prob") {
    // The pets scene through a Faster R-CNN-like detector: probabilities,
    // nothing released under 0.5, more misses and more (mostly low-scoring,
    // so mostly dropped) false positives than the ACF-like default.
    MOANA_ASSIGN_OR_RETURN(o, SynthPreset("pets"));
    o.name = "SYNTH-PETS-PROB";
    o.score_model = ScoreModel::kProbability;
    o.score_floor = 0.5;
    o.detector_recall = 0.9;
    o.false_positives_per_frame = 1.2;
    o.box_jitter = 0.04;
  } else if (name == "tud-margin") {
    // The tud scene through a DPM-like detector: raw margins, looser boxes
    // that are consistently off for a given person.
    MOANA_ASSIGN_OR_RETURN(o, SynthPreset("tud"));
    o.name = "SYNTH-TUD-MARGIN";
    o.score_model = ScoreModel::kMargin;
    o.detector_recall = 0.86;
    o.false_positives_per_frame = 0.9;
    o.box_jitter = 0.06;
    o.box_bias = 0.04;
  } else if (name == "grid") {
    o.name = "SYNTH-GRID";
    o.width = 640;
    o.height = 480;
    o.fps = 10;
    o.frames = 200;
    o.people = 6;
    o.camera_height_m = 5;
    o.camera_tilt_deg = 28;
    o.region_far_m = 20;
    o.pillars = 1;
    o.jitter_style = JitterStyle::kGrid;
    o.grid_scale_step = 1.09;
    o.grid_stride_px = 6;
    o.box_jitter = 0.03;
    o.detector_recall = 0.9;
    o.false_positives_per_frame = 0.6;
  } else if (name == "pan") {
    o.name = "SYNTH-PAN";
    o.width = 640;
    o.height = 480;
    o.fps = 10;
    o.frames = 200;
    o.people = 7;
    o.camera_height_m = 5;
    o.camera_tilt_deg = 28;
    o.region_far_m = 20;
    o.pillars = 2;
    o.pan_sweep_deg = 20;
    o.pan_sweep_period_s = 16;
    o.score_model = ScoreModel::kProbability;
    o.detector_recall = 0.92;
    o.false_positives_per_frame = 0.5;
  } else if (name == "shake") {
    o.name = "SYNTH-SHAKE";
    o.width = 640;
    o.height = 480;
    o.fps = 25;
    o.frames = 200;
    o.people = 6;
    o.camera_height_m = 3.5;
    o.camera_tilt_deg = 20;
    o.region_far_m = 16;
    o.pillars = 1;
    o.shake_px = 3;
    o.detector_recall = 0.9;
    o.false_positives_per_frame = 0.4;
  } else if (name == "lowfps") {
    o.name = "SYNTH-LOWFPS";
    o.width = 640;
    o.height = 480;
    o.fps = 5;
    o.frames = 100;
    o.people = 7;
    o.camera_height_m = 5;
    o.camera_tilt_deg = 30;
    o.region_far_m = 20;
    o.pillars = 1;
    o.speed_max_mps = 1.8;
    o.detector_recall = 0.9;
    o.false_positives_per_frame = 0.3;
  } else if (name == "highfps") {
    o.name = "SYNTH-HIGHFPS";
    o.width = 640;
    o.height = 480;
    o.fps = 30;
    o.frames = 300;
    o.people = 6;
    o.camera_height_m = 5;
    o.camera_tilt_deg = 30;
    o.region_far_m = 20;
    o.pillars = 1;
    o.detector_recall = 0.95;
    o.false_positives_per_frame = 0.2;
  } else if (name == "small") {
    o.name = "SYNTH-SMALL";
    o.width = 1920;
    o.height = 1080;
    o.fps = 25;
    o.frames = 100;
    o.people = 20;
    o.camera_height_m = 20;
    o.camera_tilt_deg = 22;
    o.camera_hfov_deg = 62;
    o.region_far_m = 80;
    o.pillars = 2;
    o.pillar_width_m = 0.8;
    o.crates = 2;
    o.illumination_drift = 0.08;
    o.detector_recall = 0.85;
    o.false_positives_per_frame = 1.0;
  } else if (name == "large") {
    o.name = "SYNTH-LARGE";
    o.width = 1280;
    o.height = 720;
    o.fps = 25;
    o.frames = 100;
    o.people = 4;
    o.camera_height_m = 1.7;
    o.camera_tilt_deg = 8;
    o.camera_hfov_deg = 60;
    o.region_far_m = 7;
    o.pillars = 0;
    o.group_fraction = 0.2;
    o.lateral_fraction = 0.8;
    o.detector_recall = 0.96;
    o.false_positives_per_frame = 0.3;
  } else {
    return absl::InvalidArgumentError(absl::StrCat("unknown synth preset '", name, "': valid presets are ",
                                                   absl::StrJoin(SynthPresetNames(), ", ")));
  }
  return o;
}

absl::Status GenerateSequence(const SynthOptions& options, const std::string& out_dir) {
  return GenerateSequence(options, out_dir, nullptr);
}

absl::Status GenerateSequence(const SynthOptions& options, const std::string& out_dir,
                              SynthSummary* summary) {
  if (out_dir.empty()) return absl::InvalidArgumentError("synth output folder is empty");
  return Run(options, &out_dir, summary);
}

absl::StatusOr<SynthSummary> SimulateSequence(const SynthOptions& options) {
  SynthSummary s;
  MOANA_RETURN_IF_ERROR(Run(options, nullptr, &s));
  return s;
}

}  // namespace moana::core
