#include "core/tracker/tracker_options.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

bool IsNumeric(const OptionField& f) {
  return f.type != OptionType::kBool && f.type != OptionType::kEnum;
}

double AsDouble(const OptionValue& v) {
  if (const double* d = std::get_if<double>(&v)) return *d;
  if (const int64_t* i = std::get_if<int64_t>(&v)) return static_cast<double>(*i);
  if (const uint64_t* u = std::get_if<uint64_t>(&v)) return static_cast<double>(*u);
  return std::get<bool>(v) ? 1 : 0;
}

OptionValue FromDouble(const OptionField& f, double x) {
  switch (f.type) {
    case OptionType::kDouble: return x;
    case OptionType::kInt:
    case OptionType::kInt64:
    case OptionType::kEnum: return static_cast<int64_t>(x);
    case OptionType::kUint64: return static_cast<uint64_t>(x);
    case OptionType::kBool: return x != 0;
  }
  return x;
}

// A value of `f` within its bounds and different from `v`.
OptionValue OtherValue(const OptionField& f, const OptionValue& v) {
  if (f.type == OptionType::kBool) return !std::get<bool>(v);
  if (f.type == OptionType::kEnum) {
    return (std::get<int64_t>(v) + 1) % static_cast<int64_t>(f.words.size());
  }
  const double x = AsDouble(v);
  const double lo = f.bounds.min, hi = f.bounds.max;
  for (double c : {x + 1, x - 1, x / 2, 0.5 * (lo + hi), 0.5, 1.0, 0.0}) {
    const OptionValue w = FromDouble(f, c);
    if (std::isfinite(c) && f.bounds.Contains(AsDouble(w)) && w != v) return w;
  }
  ADD_FAILURE() << f.name << ": no other value in " << f.bounds.ToString();
  return v;
}

TrackerOptions ValidTuned() {
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = 10;
  return o;
}

TEST(TrackerOptionsTableTest, NamesAndFlagsAreUniqueAndEveryUserFieldHasAFlag) {
  std::set<std::string> names, flags;
  for (const OptionField& f : TrackerOptionFields()) {
    EXPECT_TRUE(names.insert(f.name).second) << f.name;
    if (f.origin == OptionOrigin::kUser) {
      ASSERT_NE(*f.flag, '\0') << f.name;
      EXPECT_TRUE(flags.insert(f.flag).second) << f.flag;
    } else {
      EXPECT_EQ(*f.flag, '\0') << f.name;
    }
    EXPECT_NE(*f.help, '\0') << f.name;
    ASSERT_NE(f.get, nullptr) << f.name;
    ASSERT_NE(f.set, nullptr) << f.name;
  }
  // The composite flags stay hand-written around the table.
  for (const char* composite : {"profile", "mode", "features", "hist", "tau-f"}) {
    EXPECT_EQ(flags.count(composite), 0u) << composite;
  }
}

TEST(TrackerOptionsTableTest, KeepsEveryFlagNameOfBefore) {
  const std::set<std::string> before = {
      "tau-p", "tau-s", "n-seconds", "eta-d", "c-d", "min-score", "birth-score", "min-score-q",
      "birth-score-q", "score-window", "confirm", "max-lost", "visibility", "reid-min-gap",
      "reid-max-gap", "pos-sigma", "pixel-noise", "accel-sigma", "nms", "coast", "seed", "gate",
      "filter-noise", "ground-out", "camera-check", "stages", "camera-motion", "gate-2d",
      "occlusion"};
  std::set<std::string> flags;
  for (const OptionField& f : TrackerOptionFields()) flags.insert(f.flag);
  for (const std::string& flag : before) EXPECT_EQ(flags.count(flag), 1u) << flag;
}

TEST(TrackerOptionsTableTest, PaperValuesAreTheDefaultsOfTrackerOptions) {
  const TrackerOptions paper;
  for (const OptionField& f : TrackerOptionFields()) {
    EXPECT_EQ(f.get(paper), f.paper) << f.name;
  }
}

TEST(TrackerOptionsTableTest, TunedDiffersFromThePaperWhereBenchmarksSaySo) {
  const TrackerOptions tuned = TrackerOptions::Tuned();
  std::set<std::string> differ;
  for (const OptionField& f : TrackerOptionFields()) {
    EXPECT_EQ(f.get(tuned), f.tuned) << f.name;
    if (f.paper != f.tuned) differ.insert(f.name);
  }
  EXPECT_EQ(differ, (std::set<std::string>{"tau_p_m", "tau_s", "appearance.normalize_by_stored",
                                           "pixel_noise_frac", "anisotropic_gate",
                                           "camera_noise_output"}));
  EXPECT_EQ(tuned.tau_p_m, 1.5);
  EXPECT_EQ(tuned.tau_s, 0.10);
}

TEST(TrackerOptionsTableTest, EveryFieldIsBoundedAndItsDefaultsAreWithinBounds) {
  for (const OptionField& f : TrackerOptionFields()) {
    if (!IsNumeric(f)) {
      EXPECT_GE(f.words.size(), 2u) << f.name;
      if (f.type == OptionType::kBool) {
        EXPECT_EQ(f.words.size(), 2u) << f.name;
      }
      continue;
    }
    EXPECT_TRUE(f.words.empty()) << f.name;
    EXPECT_LT(f.bounds.min, f.bounds.max) << f.name;
    EXPECT_FALSE(f.bounds.Contains(std::numeric_limits<double>::quiet_NaN())) << f.name;
    // Bounded on at least one side (min_score's +inf would reject every box).
    EXPECT_FALSE(f.bounds.Contains(-INFINITY) && f.bounds.Contains(INFINITY)) << f.name;
    if (f.origin == OptionOrigin::kStream) continue;  // set by the caller
    EXPECT_OK(CheckOptionBounds(f, f.paper, "")) << f.name;
    EXPECT_OK(CheckOptionBounds(f, f.tuned, "")) << f.name;
  }
}

TEST(TrackerOptionsTableTest, ValidateRefusesEveryOutOfBoundsValueNamingTheField) {
  ASSERT_OK(ValidTuned().Validate());
  int checked = 0;
  for (const OptionField& f : TrackerOptionFields()) {
    if (!IsNumeric(f) || f.origin == OptionOrigin::kServer) continue;
    const double step = f.type == OptionType::kDouble ? 1e-9 * std::max(1.0, std::abs(f.bounds.min)) : 1;
    std::vector<double> outside;
    if (std::isfinite(f.bounds.min)) {
      outside.push_back(f.bounds.min_inclusive ? f.bounds.min - step : f.bounds.min);
    }
    if (std::isfinite(f.bounds.max)) {
      outside.push_back(f.bounds.max_inclusive ? f.bounds.max * (1 + 1e-9) + step
                                               : f.bounds.max);
    }
    if (f.type == OptionType::kDouble) outside.push_back(std::numeric_limits<double>::quiet_NaN());
    if (f.type == OptionType::kUint64) outside.clear();  // every seed is a seed
    for (double x : outside) {
      TrackerOptions o = ValidTuned();
      f.set(o, FromDouble(f, x));
      EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr(absl::StrCat("tracker.", f.name, ":"))))
          << f.name << " = " << x;
      ++checked;
    }
  }
  EXPECT_GT(checked, 100);
}

TEST(TrackerOptionsTableTest, AppearanceMemoryOfABillionSecondsIsRefused) {
  TrackerOptions o = ValidTuned();
  o.appearance_seconds = 1e9;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("tracker.appearance_seconds")));
}

TEST(TrackerOptionsTableTest, CrossFieldRulesStillHold) {
  TrackerOptions o = ValidTuned();
  o.pixel_noise_frac = 0;  // the tuned gate needs the camera noise model
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("pixel_noise_frac must be > 0")));
  o = ValidTuned();
  o.reid_max_gap_s = 0.5;
  EXPECT_THAT(o.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("reid_max_gap_s")));
  o = ValidTuned();
  o.camera_motion.probe_features = o.camera_motion.max_features + 1;
  EXPECT_THAT(o.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("probe_features")));
  o = ValidTuned();
  o.appearance.use_rgb = o.appearance.use_lbp = o.appearance.use_gradient = false;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("use_rgb")));
}

TEST(TrackerOptionsTableTest, SetThenGetGivesTheValueBackForEveryField) {
  for (const OptionField& f : TrackerOptionFields()) {
    TrackerOptions o;
    const OptionValue v = OtherValue(f, f.get(o));
    f.set(o, v);
    EXPECT_EQ(f.get(o), v) << f.name;
  }
}

TEST(TrackerOptionsTableTest, TextIsSortedAndChangesWithEveryField) {
  const TrackerOptions base = ValidTuned();
  const std::string text = TrackerOptionsText(base);
  const std::vector<std::string> parts = absl::StrSplit(text, ' ');
  EXPECT_EQ(parts.size(), TrackerOptionFields().size());
  EXPECT_TRUE(std::is_sorted(parts.begin(), parts.end()));
  for (const OptionField& f : TrackerOptionFields()) {
    TrackerOptions o = base;
    f.set(o, OtherValue(f, f.get(o)));
    EXPECT_NE(TrackerOptionsText(o), text) << f.name;
  }
  // The last digit of a double counts.
  TrackerOptions o = base;
  o.tau_p_m = std::nextafter(o.tau_p_m, 2.0);
  EXPECT_NE(TrackerOptionsText(o), text);
}

TEST(TrackerOptionsTableTest, FormattedValuesParseBackExactly) {
  TrackerOptions o = ValidTuned();
  o.eta_d = 1.0 / 3.0;
  o.seed = std::numeric_limits<uint64_t>::max();
  o.occlusion_policy = TrackerOptions::OcclusionPolicy::kCoast;
  for (const OptionField& f : TrackerOptionFields()) {
    const OptionValue v = f.get(o);
    ASSERT_OK_AND_ASSIGN(OptionValue back, ParseOptionValue(f, FormatOptionValue(f, v)));
    EXPECT_EQ(back, v) << f.name << " " << FormatOptionValue(f, v);
  }
  EXPECT_EQ(FormatOptionValue(*FindTrackerOption("min_score"), -INFINITY), "-inf");
  EXPECT_EQ(FormatOptionValue(*FindTrackerOption("occlusion_policy"), int64_t{1}), "coast");
  EXPECT_EQ(FindTrackerOption("no_such_field"), nullptr);
  EXPECT_THAT(ParseOptionValue(*FindTrackerOption("scale_gate_2d"), "wide"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("fixed or box")));
}

}  // namespace
}  // namespace moana::core
