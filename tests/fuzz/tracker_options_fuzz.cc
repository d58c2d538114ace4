// Fuzz target: the tracker options as text (the options table's
// ParseOptionValue, what the CLI flags and the options text are read with),
// their validation, and a tracker created from options that validate.
//
// Input: "name=value" pairs separated by whitespace, applied in order to
// TrackerOptions::Tuned().
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "core/tracker/tracker.h"
#include "core/tracker/tracker_options.h"
#include "tests/fuzz/fuzz_support.h"

namespace {

using moana::core::OptionField;
using moana::core::OptionValue;

constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;

// Parse(Format(v)) gives v back (NaN stays NaN).
void CheckRoundTrip(const OptionField& field, const OptionValue& v) {
  const std::string text = moana::core::FormatOptionValue(field, v);
  absl::StatusOr<OptionValue> back = moana::core::ParseOptionValue(field, text);
  moana::fuzz::Check(back.ok(), absl::StrCat(field.name, ": '", text,
                                             "' (formatted) does not parse: ",
                                             back.status().ToString()));
  bool same = *back == v;
  if (!same && std::holds_alternative<double>(v) && std::holds_alternative<double>(*back)) {
    same = std::isnan(std::get<double>(v)) && std::isnan(std::get<double>(*back));
  }
  moana::fuzz::Check(same, absl::StrCat(field.name, ": '", text, "' parses to another value"));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  moana::core::TrackerOptions options = moana::core::TrackerOptions::Tuned();
  options.frame_rate_hz = 10;

  for (absl::string_view pair : absl::StrSplit(text, absl::ByAnyChar(" \n\t"), absl::SkipEmpty())) {
    const size_t eq = pair.find('=');
    if (eq == absl::string_view::npos) continue;
    const OptionField* field = moana::core::FindTrackerOption(pair.substr(0, eq));
    if (field == nullptr) continue;
    absl::StatusOr<OptionValue> v = moana::core::ParseOptionValue(*field, pair.substr(eq + 1));
    moana::fuzz::CheckError(v.status(), "ParseOptionValue", {kInvalid});
    if (!v.ok()) continue;
    CheckRoundTrip(*field, *v);
    const absl::Status bounds = moana::core::CheckOptionBounds(*field, *v, "tracker.");
    moana::fuzz::CheckError(bounds, "CheckOptionBounds", {kInvalid});
    if (!bounds.ok()) {
      moana::fuzz::Check(bounds.message().find(field->name) != absl::string_view::npos,
                         "CheckOptionBounds's error does not name the field: " + bounds.ToString());
    }
    field->set(options, *v);

  }
  const absl::Status valid = options.Validate();
  moana::fuzz::CheckError(valid, "TrackerOptions::Validate", {kInvalid});
  absl::StatusOr<std::unique_ptr<moana::core::Tracker>> tracker =
      moana::core::Tracker::Create(options, nullptr);
  moana::fuzz::Check(tracker.ok() == valid.ok(),
                     "Tracker::Create and Validate disagree: " + tracker.status().ToString());
  if (!tracker.ok()) return 0;
  // The text compared on resume holds every field, each of which parses.
  const std::string all = moana::core::TrackerOptionsText(options);
  for (absl::string_view pair : absl::StrSplit(all, ' ')) {
    const size_t eq = pair.find('=');
    moana::fuzz::Check(eq != absl::string_view::npos, "options text without '='");
    const OptionField* field = moana::core::FindTrackerOption(pair.substr(0, eq));
    moana::fuzz::Check(field != nullptr, absl::StrCat("options text names no field: ", pair));
    moana::fuzz::Check(moana::core::ParseOptionValue(*field, pair.substr(eq + 1)).ok(),
                       absl::StrCat("options text value does not parse: ", pair));
  }
  for (int f = 1; f <= 3; ++f) {
    moana::core::FrameInput in;
    in.frame_index = f;
    in.timestamp_s = f * 0.1;
    in.detections = {{{100, 80, 30, 80}, 60, -1}, {{104, 82, 30, 80}, 20, -1}};
    absl::StatusOr<moana::core::StepResult> step = (*tracker)->Step(in);
    moana::fuzz::CheckError(step.status(), "Tracker::Step",
                            {kInvalid, absl::StatusCode::kResourceExhausted});
  }

  return 0;
}
