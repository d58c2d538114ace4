// Helpers shared by the camera model files of core/geometry. Not a public
// API: include only from core/geometry/*.cc.
#ifndef MOANA_CORE_GEOMETRY_CAMERA_INTERNAL_H_
#define MOANA_CORE_GEOMETRY_CAMERA_INTERNAL_H_

#include <cstddef>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace moana::core::geometry_internal {

// A line or word of a camera text as an error message quotes it: in single
// quotes, at most kQuotedBytes of it, with its length when cut, so that a
// message never grows with the input (the service sends messages in a gRPC
// trailer, which has an 8 KB limit; storage::QuoteInput is the service's
// own, which core/ does not see).
inline constexpr size_t kQuotedBytes = 64;
std::string Quoted(absl::string_view text);

// "%.10g".
std::string FormatNumber(double v);

// The largest image width or height a camera file may declare (pixels): an
// int holds it, and no camera of ours is near it.
inline constexpr double kMaxImageSide = 1 << 20;

// A strict, whole-string, finite number; nullopt otherwise.
std::optional<double> ParseNumber(const std::string& s);

// The numbers that follow each keyword of a "moana-camera v1" body, keyed by
// keyword, with the line where the keyword stood.
struct KeyedNumbers {
  std::vector<double> values;
  int line = 0;
};
using CameraSections = std::map<std::string, KeyedNumbers>;

// Parsed "moana-camera v1" text: image size, model keyword and sections.
struct MoanaCameraText {
  int width = 0;
  int height = 0;
  std::string model;  // "projection", "tsai" or "brown"
  int model_line = 0;
  CameraSections sections;
};
absl::StatusOr<MoanaCameraText> ParseMoanaCameraText(const std::string& text,
                                                     const std::string& source_name);

// Returns the `count` numbers of section `key`; INVALID_ARGUMENT naming the
// source, key and line otherwise.
absl::StatusOr<std::vector<double>> SectionValues(const MoanaCameraText& text,
                                                  const std::string& key, size_t count,
                                                  const std::string& source_name);

// "moana-camera v1\nimage_size W H\n<model>\n".
std::string MoanaHeader(int width, int height, const std::string& model);
// "<key> v0 v1 ...\n" or, with `rows` > 1, the key on its own line and the
// values in `rows` lines.
std::string MoanaSection(const std::string& key, const std::vector<double>& values, int rows = 1);

// Ground-plane intersection of the ray centre + s * direction (s > 0) with
// Z = plane_z; nullopt when parallel or behind.
std::optional<Eigen::Vector3d> IntersectRayWithPlaneZ(const Eigen::Vector3d& centre,
                                                      const Eigen::Vector3d& direction,
                                                      double plane_z);

}  // namespace moana::core::geometry_internal

#endif  // MOANA_CORE_GEOMETRY_CAMERA_INTERNAL_H_
