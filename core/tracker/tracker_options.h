// The one table of the tracker's options: every field of TrackerOptions,
// nested ones included, named once with its dotted name (the proto field
// path), CLI flag, help, bounds, type, paper and tuned values, and access.
//
// What is generated from it, so that the copies cannot disagree:
//   - the CLI flags and their help (core/cli/track_command.cc);
//   - the bounds part of TrackerOptions::Validate();
//   - TrackerOptions::Tuned() (the paper values with the tuned ones applied);
//   - the options text compared when a stream resumes
//     (server/sqlite_result_sink.cc);
//   - the proto mapping, by field name through protobuf reflection
//     (proto/tracker_options_proto.h; core itself knows no protobuf).
//
//   for (const core::OptionField& f : core::TrackerOptionFields()) {
//     std::printf("%s = %s\n", f.name, core::FormatOptionValue(f, f.get(options)).c_str());
//   }
//
// Thread-safety: the table is built once, on first use, and is immutable.
#ifndef MOANA_CORE_TRACKER_TRACKER_OPTIONS_H_
#define MOANA_CORE_TRACKER_TRACKER_OPTIONS_H_

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/tracker/tracker.h"

namespace moana::core {

enum class OptionType {
  kDouble,
  kInt,     // int
  kInt64,   // int64_t
  kUint64,  // uint64_t
  kBool,    // words[0] = false, words[1] = true
  kEnum,    // words[i] names the enumerator of value i
};

// One option's value: kDouble as double; kInt, kInt64 and kEnum (its
// enumerator's value) as int64_t; kUint64 as uint64_t; kBool as bool.
using OptionValue = std::variant<bool, int64_t, uint64_t, double>;

// A closed or open interval on a numeric option (doubles, integers). Every
// numeric field has one; bools and enums are bounded by their words.
struct OptionBounds {
  double min = 0;
  double max = 0;
  bool min_inclusive = true;
  bool max_inclusive = true;

  bool Contains(double v) const;
  // "[1, 100]", "(0, 255]", ...
  std::string ToString() const;
};

// Who sets a field.
enum class OptionOrigin {
  kUser,    // a per-stream option: CLI flag, proto field, options text
  kStream,  // set from the stream by the caller (the frame rate): no flag, no proto field
  kServer,  // set by the server (export_galleries): no flag, no proto field
};

struct OptionField {
  const char* name;  // dotted, as the proto field path: "appearance.tau_color"
  const char* flag;  // CLI flag without "--"; empty for kStream / kServer fields
  const char* help;  // one line, without defaults or bounds (the help adds them)
  OptionType type;
  OptionBounds bounds;             // numeric types only
  std::vector<const char*> words;  // kBool (off, on) and kEnum only
  OptionValue paper;               // in TrackerOptions()
  OptionValue tuned;               // in TrackerOptions::Tuned()
  OptionOrigin origin = OptionOrigin::kUser;
  OptionValue (*get)(const TrackerOptions&) = nullptr;
  // `value` must hold the alternative of `type` (see OptionValue).
  void (*set)(TrackerOptions&, const OptionValue& value) = nullptr;
};

/// Every field of TrackerOptions, in declaration order. Never empty.
/// AppearanceOptions::samples is not listed: the tracker overwrites it from
/// appearance_seconds (TrackerOptions::SamplesPerCell).
const std::vector<OptionField>& TrackerOptionFields();

/// The field of that dotted name, or null.
const OptionField* FindTrackerOption(absl::string_view name);

/// The value as text: doubles with %.17g (exact round trip; "inf", "-inf"),
/// integers in decimal, bools and enums as their words.
std::string FormatOptionValue(const OptionField& field, const OptionValue& value);

/// Parses FormatOptionValue's text (also "true"/"false" for bools) into the
/// field's type. INVALID_ARGUMENT when the text is not a value of that type;
/// no bounds check.
absl::StatusOr<OptionValue> ParseOptionValue(const OptionField& field, absl::string_view text);

/// OK when `value` is within the field's bounds (numeric) or names one of
/// its words (enum); else INVALID_ARGUMENT "<prefix><name>: <value> is not
/// in <bounds>". NaN is never within bounds.
absl::Status CheckOptionBounds(const OptionField& field, const OptionValue& value,
                               absl::string_view prefix);

/// CheckOptionBounds of every kUser and kStream field of `options`, with the
/// prefix "tracker.". The bounds part of TrackerOptions::Validate().
absl::Status ValidateOptionBounds(const TrackerOptions& options);

/// Every field as `name=value`, sorted by name, separated by single spaces;
/// two options give the same text exactly when every field is equal
/// (doubles compared by value with %.17g). Compared when a stream resumes.
std::string TrackerOptionsText(const TrackerOptions& options);

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_TRACKER_OPTIONS_H_
