#include "core/geometry/camera_internal.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace moana::core::geometry_internal {

std::string Quoted(absl::string_view text) {
  if (text.size() <= kQuotedBytes) return absl::StrCat("'", text, "'");
  return absl::StrCat("'", text.substr(0, kQuotedBytes), "...' (", text.size(), " bytes)");
}

std::string FormatNumber(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.10g", v);
  return buf;
}

std::optional<double> ParseNumber(const std::string& s) {
  if (s.empty()) return std::nullopt;
  const char* begin = s.c_str();
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(begin, &end);
  if (end != begin + s.size() || errno == ERANGE || !std::isfinite(v)) return std::nullopt;
  return v;
}

namespace {

bool IsKeyword(const std::string& token) {
  return !token.empty() && (std::isalpha(static_cast<unsigned char>(token[0])) || token[0] == '_') &&
         !ParseNumber(token).has_value();
}

}  // namespace

absl::StatusOr<MoanaCameraText> ParseMoanaCameraText(const std::string& text,
                                                     const std::string& source_name) {
  MoanaCameraText out;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  bool seen_header = false;
  bool seen_size = false;
  std::string current_key;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream tokens(line);
    std::vector<std::string> words;
    for (std::string w; tokens >> w;) words.push_back(w);
    if (words.empty()) continue;
    if (!seen_header) {
      if (words.size() != 2 || words[0] != "moana-camera" || words[1] != "v1") {
        return absl::InvalidArgumentError(absl::StrCat(
            source_name, ":", line_no, ": expected the header 'moana-camera v1', got ", Quoted(line)));
      }
      seen_header = true;
      continue;
    }
    if (!seen_size) {
      if (words.size() != 3 || words[0] != "image_size") {
        return absl::InvalidArgumentError(absl::StrCat(
            source_name, ":", line_no, ": expected 'image_size <W> <H>', got ", Quoted(line)));
      }
      const auto w = ParseNumber(words[1]);
      const auto h = ParseNumber(words[2]);
      if (!w || !h || *w < 0 || *h < 0 || *w != std::floor(*w) || *h != std::floor(*h) ||
          *w > kMaxImageSide || *h > kMaxImageSide) {
        return absl::InvalidArgumentError(absl::StrCat(
            source_name, ":", line_no, ": image_size needs two integers in [0, ",
            kMaxImageSide, "], got ", Quoted(line)));
      }
      out.width = static_cast<int>(*w);
      out.height = static_cast<int>(*h);
      seen_size = true;
      continue;
    }
    size_t first = 0;
    if (out.model.empty()) {
      if (words.size() != 1 || !IsKeyword(words[0])) {
        return absl::InvalidArgumentError(absl::StrCat(
            source_name, ":", line_no,
            ": expected the model keyword (projection, tsai or brown), got ", Quoted(line)));
      }
      out.model = words[0];
      out.model_line = line_no;
      // Numbers right after the model keyword (the projection matrix) are
      // the section named after the model.
      current_key = out.model;
      out.sections[current_key].line = line_no;
      continue;
    }
    if (IsKeyword(words[0])) {
      current_key = words[0];
      if (out.sections.count(current_key)) {
        return absl::InvalidArgumentError(
            absl::StrCat(source_name, ":", line_no, ": ", Quoted(current_key), " appears twice"));
      }
      out.sections[current_key].line = line_no;
      first = 1;
    }
    if (current_key.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat(source_name, ":", line_no, ": numbers before any keyword: ", Quoted(line)));
    }
    for (size_t i = first; i < words.size(); ++i) {
      const auto v = ParseNumber(words[i]);
      if (!v) {
        return absl::InvalidArgumentError(absl::StrCat(source_name, ":", line_no, ": field ",
                                                       Quoted(current_key), ": ", Quoted(words[i]),
                                                       " is not a finite number"));
      }
      out.sections[current_key].values.push_back(*v);
    }
  }
  if (!out.model.empty() && out.sections.count(out.model) &&
      out.sections[out.model].values.empty()) {
    out.sections.erase(out.model);
  }
  if (!seen_header) {
    return absl::InvalidArgumentError(
        absl::StrCat(source_name, ": empty file: expected the header 'moana-camera v1'"));
  }
  if (!seen_size) {
    return absl::InvalidArgumentError(absl::StrCat(source_name, ": missing 'image_size <W> <H>'"));
  }
  if (out.model.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(source_name, ": missing the model keyword"));
  }
  return out;
}

absl::StatusOr<std::vector<double>> SectionValues(const MoanaCameraText& text,
                                                  const std::string& key, size_t count,
                                                  const std::string& source_name) {
  auto it = text.sections.find(key);
  if (it == text.sections.end()) {
    return absl::InvalidArgumentError(absl::StrCat(source_name, ": ", text.model, " camera: missing '",
                                                   key, "' (", count, " numbers)"));
  }
  if (it->second.values.size() != count) {
    return absl::InvalidArgumentError(absl::StrCat(source_name, ":", it->second.line, ": '", key,
                                                   "' needs ", count, " numbers, got ",
                                                   it->second.values.size()));
  }
  return it->second.values;
}

std::string MoanaHeader(int width, int height, const std::string& model) {
  return absl::StrCat("moana-camera v1\nimage_size ", width, " ", height, "\n", model, "\n");
}

std::string MoanaSection(const std::string& key, const std::vector<double>& values, int rows) {
  std::string out = key;
  const size_t per_row = rows > 1 ? values.size() / rows : values.size();
  for (size_t i = 0; i < values.size(); ++i) {
    if (rows > 1 && i % per_row == 0) {
      out += "\n";
    } else {
      out += " ";
    }
    out += FormatNumber(values[i]);
  }
  out += "\n";
  return out;
}

std::optional<Eigen::Vector3d> IntersectRayWithPlaneZ(const Eigen::Vector3d& centre,
                                                      const Eigen::Vector3d& direction,
                                                      double plane_z) {
  if (std::abs(direction.z()) < 1e-12 * direction.norm()) return std::nullopt;
  const double s = (plane_z - centre.z()) / direction.z();
  if (!(s > 0)) return std::nullopt;
  return centre + s * direction;
}

}  // namespace moana::core::geometry_internal
