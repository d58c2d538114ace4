// A SORT baseline (Bewley et al., "Simple Online and Realtime Tracking",
// ICIP 2016), written here from the paper's description and its published
// parameter values, so that MOANA can be compared with the tracker people
// pick instead on sequences nobody has peer results for (our generated ones).
// Not part of the product: a benchmark instrument.
//
// Per frame: every track's box is predicted by a constant-velocity Kalman
// filter on (centre x, centre y, area, aspect ratio); detections and
// predictions are matched by the Hungarian algorithm on IoU, pairs below
// --iou (0.3) rejected; unmatched detections start tracks; a track unmatched
// for more than --max-age frames (1) is deleted; a track is output from its
// --min-hits-th (3) consecutive match on (and during the first --min-hits
// frames of the sequence), with its filtered box. Every detection is used,
// whatever its score (as SORT is run on public detections).
//
//   sort_baseline_bench SEQ_DIR -o RESULT.txt [--det FILE] [--iou 0.3] [--max-age 1] [--min-hits 3]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "Eigen/LU"
#include "absl/strings/str_cat.h"
#include "core/common/args.h"
#include "core/common/assignment.h"
#include "core/mot/mot_io.h"

namespace {

namespace core = moana::core;

using State = Eigen::Matrix<double, 7, 1>;  // x, y, s, r, vx, vy, vs
using Cov = Eigen::Matrix<double, 7, 7>;
using Meas = Eigen::Matrix<double, 4, 1>;

Meas ToMeas(const core::Box& b) {
  Meas z;
  z << b.left + b.width / 2, b.top + b.height / 2, b.width * b.height, b.width / b.height;
  return z;
}

core::Box ToBox(const State& x) {
  const double s = std::max(x(2), 1e-6), r = std::max(x(3), 1e-6);
  const double w = std::sqrt(s * r), h = s / w;
  return {x(0) - w / 2, x(1) - h / 2, w, h};
}

struct Track {
  int id = 0;
  State x;
  Cov p;
  int hits = 0;             // consecutive matches
  int since_update = 0;     // frames since the last match
};

class SortTracker {
 public:
  SortTracker(double iou, int max_age, int min_hits)
      : iou_(iou), max_age_(max_age), min_hits_(min_hits) {
    f_.setIdentity();
    f_(0, 4) = f_(1, 5) = f_(2, 6) = 1;
    h_.setZero();
    for (int i = 0; i < 4; ++i) h_(i, i) = 1;
    r_.setIdentity();
    r_(2, 2) = r_(3, 3) = 10;
    q_.setIdentity();
    q_(6, 6) = 0.01 * 0.01;
    q_(4, 4) = q_(5, 5) = 0.01;
  }

  std::vector<std::pair<int, core::Box>> Step(int frame, const std::vector<core::Box>& dets) {
    for (Track& t : tracks_) {
      if (t.x(6) + t.x(2) <= 0) t.x(6) = 0;
      t.x = f_ * t.x;
      t.p = f_ * t.p * f_.transpose() + q_;
      ++t.since_update;
      if (t.since_update > 1) t.hits = 0;
    }
    Eigen::MatrixXd cost = Eigen::MatrixXd::Constant(tracks_.size(), dets.size(), core::kForbidden);
    for (size_t i = 0; i < tracks_.size(); ++i) {
      const core::Box pred = ToBox(tracks_[i].x);
      for (size_t j = 0; j < dets.size(); ++j) {
        const double v = core::Iou(pred, dets[j]);
        if (v >= iou_) cost(i, j) = -v;
      }
    }
    const std::vector<int> m = core::SolveAssignment(cost);
    std::vector<bool> used(dets.size(), false);
    for (size_t i = 0; i < tracks_.size(); ++i) {
      if (m[i] < 0) continue;
      used[m[i]] = true;
      Track& t = tracks_[i];
      const Meas y = ToMeas(dets[m[i]]) - h_ * t.x;
      const Eigen::Matrix4d s = h_ * t.p * h_.transpose() + r_;
      const Eigen::Matrix<double, 7, 4> k = t.p * h_.transpose() * s.inverse();
      t.x += k * y;
      t.p = (Cov::Identity() - k * h_) * t.p;
      t.since_update = 0;
      ++t.hits;
    }
    for (size_t j = 0; j < dets.size(); ++j) {
      if (used[j]) continue;
      Track t;
      t.id = next_id_++;
      t.x.setZero();
      t.x.head<4>() = ToMeas(dets[j]);
      t.p.setIdentity();
      t.p.block<3, 3>(4, 4) *= 1000;
      t.p *= 10;
      t.hits = 1;
      tracks_.push_back(t);
    }
    std::vector<std::pair<int, core::Box>> out;
    for (const Track& t : tracks_) {
      if (t.since_update < 1 && (t.hits >= min_hits_ || frame <= min_hits_)) {
        out.emplace_back(t.id, ToBox(t.x));
      }
    }
    tracks_.erase(std::remove_if(tracks_.begin(), tracks_.end(),
                                 [&](const Track& t) { return t.since_update > max_age_; }),
                  tracks_.end());
    return out;
  }

 private:
  double iou_;
  int max_age_, min_hits_;
  Cov f_, q_;
  Eigen::Matrix<double, 4, 7> h_;
  Eigen::Matrix4d r_;
  std::vector<Track> tracks_;
  int next_id_ = 1;
};

int Fail(const std::string& message) {
  std::fprintf(stderr, "sort_baseline: %s\n", message.c_str());
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  moana::common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1);
  if (!st.ok()) return Fail(std::string(st.message()));
  const std::string output = args.GetString("output", "");
  const std::string det = args.GetString("det", "");
  auto iou = args.GetDouble("iou", 0.3);
  auto max_age = args.GetInt("max-age", 1);
  auto min_hits = args.GetInt("min-hits", 3);
  if (!iou.ok() || !max_age.ok() || !min_hits.ok()) return Fail("bad --iou/--max-age/--min-hits");
  st = args.CheckAllUsed();
  if (!st.ok()) return Fail(std::string(st.message()));
  if (args.positionals().size() != 1 || output.empty()) {
    return Fail("usage: sort_baseline SEQ_DIR -o RESULT.txt [--det FILE] [--iou 0.3] "
                "[--max-age 1] [--min-hits 3]");
  }
  auto seq = core::LoadSequence(args.positionals()[0]);
  if (!seq.ok()) return Fail(std::string(seq.status().message()));
  if (!det.empty()) {
    auto rows = core::ReadMotFile(det, core::MotFileKind::kDetections, seq->info.seq_length);
    if (!rows.ok()) return Fail(std::string(rows.status().message()));
    seq->detections = *rows;
  }
  const std::map<int, std::vector<core::MotRow>> by_frame = core::GroupByFrame(seq->detections);
  SortTracker tracker(*iou, static_cast<int>(*max_age), static_cast<int>(*min_hits));
  std::vector<core::MotRow> out;
  for (int f = 1; f <= seq->info.seq_length; ++f) {
    std::vector<core::Box> boxes;
    auto it = by_frame.find(f);
    if (it != by_frame.end()) {
      for (const core::MotRow& r : it->second) boxes.push_back(r.box);
    }
    for (const auto& [id, box] : tracker.Step(f, boxes)) {
      core::MotRow row;
      row.frame = f;
      row.id = id;
      row.box = box;
      row.conf = 1;
      out.push_back(row);
    }
  }
  st = core::WriteMotFile(output, out);
  if (!st.ok()) return Fail(std::string(st.message()));
  std::fprintf(stderr, "sort_baseline: wrote %zu rows to %s\n", out.size(), output.c_str());
  return 0;
}
