#include "core/geometry/camera_check.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/median.h"

namespace moana::core {

absl::Status CameraCheckOptions::Validate() const {
  if (boxes < 1 || boxes > 100000) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera_check.boxes must be in [1, 100000], got ", boxes));
  }
  if (!(min_plausible_share > 0 && min_plausible_share <= 1)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera_check.min_plausible_share must be in (0, 1], got ", min_plausible_share));
  }
  if (!(min_height_m > 0 && max_height_m > min_height_m && std::isfinite(max_height_m))) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera_check.min_height_m/max_height_m must satisfy 0 < min < max, got ", min_height_m,
        ", ", max_height_m));
  }
  if (!(min_median_height_m > 0 && max_median_height_m > min_median_height_m &&
        std::isfinite(max_median_height_m))) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera_check.min_median_height_m/max_median_height_m must satisfy 0 < min < max, got ",
        min_median_height_m, ", ", max_median_height_m));
  }
  return absl::OkStatus();
}

CameraCheck::CameraCheck(const CameraCheckOptions& options) : options_(options) {}

void CameraCheck::Add(const Camera& camera, const Box& box) {
  if (state_ != State::kPending) return;
  ++seen_;
  absl::StatusOr<BoxGeometry> g = MeasureBox(camera, box);
  if (!g.ok() || !std::isfinite(g->height_m) || !(g->height_m > 0)) {
    ++behind_or_above_;
  } else {
    ++measured_;
    heights_.push_back(g->height_m);
    if (g->height_m >= options_.min_height_m && g->height_m <= options_.max_height_m) {
      ++plausible_;
    }
  }
  if (seen_ >= options_.boxes) Decide();
}

void CameraCheck::Decide() {
  const double median = common::Median(heights_);
  const double share = static_cast<double>(plausible_) / seen_;
  const std::string figures = absl::StrFormat(
      "of the first %d boxes %d fall above the horizon or behind the camera, %d measure as "
      "people %.1f-%.1f m tall (%.0f %%); median measured height %.2f m",
      seen_, behind_or_above_, plausible_, options_.min_height_m,
      options_.max_height_m, 100 * share, median);
  if (share < options_.min_plausible_share) {
    state_ = State::kUnusable;
    reason_ = absl::StrFormat("camera unusable: %s (need %.0f %%)", figures,
                              100 * options_.min_plausible_share);
  } else if (median < options_.min_median_height_m || median > options_.max_median_height_m) {
    state_ = State::kUnusable;
    reason_ = absl::StrFormat(
        "camera unusable: %s, outside %.1f-%.1f m (its scale is wrong)", figures,
        options_.min_median_height_m, options_.max_median_height_m);
  } else {
    state_ = State::kUsable;
    reason_ = absl::StrCat("camera checked: ", figures);
  }
  heights_.clear();
  heights_.shrink_to_fit();
}

CameraCheck::Saved CameraCheck::Save() const {
  Saved s;
  s.state = static_cast<int>(state_);
  s.seen = seen_;
  s.measured = measured_;
  s.behind_or_above = behind_or_above_;
  s.plausible = plausible_;
  s.heights = heights_;
  s.reason = reason_;
  return s;
}

void CameraCheck::Load(const Saved& s) {
  state_ = static_cast<State>(std::clamp(s.state, 0, 2));
  seen_ = s.seen;
  measured_ = s.measured;
  behind_or_above_ = s.behind_or_above;
  plausible_ = s.plausible;
  heights_ = s.heights;
  reason_ = s.reason;
}

}  // namespace moana::core
