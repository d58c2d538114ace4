#include "core/mot/mot_io.h"

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace moana::core {
namespace {

std::string Trim(const std::string& s) {
  size_t b = 0;
  size_t e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

// Splits one CSV line: by commas when it has any, else by whitespace.
std::vector<std::string> SplitFields(const std::string& line) {
  std::vector<std::string> out;
  if (line.find(',') != std::string::npos) {
    size_t start = 0;
    while (true) {
      const size_t comma = line.find(',', start);
      out.push_back(Trim(line.substr(start, comma - start)));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    // A trailing comma ("1,2,...,-1,") leaves one empty last field: drop it.
    if (out.size() > 1 && out.back().empty()) out.pop_back();
  } else {
    std::istringstream in(line);
    std::string tok;
    while (in >> tok) out.push_back(tok);
  }
  return out;
}

// Parses a finite number; the error names the field.
absl::StatusOr<double> ParseNumber(const std::string& where, int field, const char* name,
                                   const std::string& text) {
  if (text.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": field ", field, " (", name, ") is empty"));
  }
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || errno == ERANGE) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": field ", field, " (", name, ") is '", text, "': not a number"));
  }
  if (!std::isfinite(v)) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": field ", field, " (", name, ") is ", text, ": must be finite"));
  }
  return v;
}

absl::StatusOr<int> ParseInteger(const std::string& where, int field, const char* name,
                                 const std::string& text) {
  MOANA_ASSIGN_OR_RETURN(const double v, ParseNumber(where, field, name, text));
  if (v != std::floor(v) || std::fabs(v) > 2e9) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": field ", field, " (", name, ") is ", text, ": must be an integer"));
  }
  return static_cast<int>(v);
}

absl::StatusOr<std::vector<MotRow>> ReadMotFileImpl(const std::string& path, MotFileKind kind,
                                                    int max_frame) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    if (!std::filesystem::exists(path)) {
      return absl::NotFoundError(absl::StrCat(path, ": no such file"));
    }
    return absl::PermissionDeniedError(absl::StrCat(path, ": cannot be opened"));
  }
  std::vector<MotRow> rows;
  std::set<std::pair<int, int>> seen;  // (frame, id) for the duplicate check
  // MOT16/17 gt (9 columns: ..., conf, class, visibility) is told apart from
  // MOT15 gt (10 columns with world x, y, z) by the first row.
  int style = 0;  // 0 unknown, 1 MOT15 (world), 2 MOT16/17 (class, visibility)
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (Trim(line).empty()) continue;
    const std::string where = absl::StrCat(path, ":", line_no);
    const std::vector<std::string> f = SplitFields(line);
    if (f.size() < 6 || f.size() > 10) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": has ", f.size(), " fields: expected 6 to 10"));
    }
    if (style == 0) {
      style = (kind == MotFileKind::kGroundTruth && f.size() == 9) ? 2 : 1;
    }
    MotRow row;
    MOANA_ASSIGN_OR_RETURN(row.frame, ParseInteger(where, 1, "frame", f[0]));
    MOANA_ASSIGN_OR_RETURN(row.id, ParseInteger(where, 2, "id", f[1]));
    MOANA_ASSIGN_OR_RETURN(row.box.left, ParseNumber(where, 3, "bb_left", f[2]));
    MOANA_ASSIGN_OR_RETURN(row.box.top, ParseNumber(where, 4, "bb_top", f[3]));
    MOANA_ASSIGN_OR_RETURN(row.box.width, ParseNumber(where, 5, "bb_width", f[4]));
    MOANA_ASSIGN_OR_RETURN(row.box.height, ParseNumber(where, 6, "bb_height", f[5]));
    if (f.size() > 6) {
      MOANA_ASSIGN_OR_RETURN(row.conf, ParseNumber(where, 7, "conf", f[6]));
    }
    if (row.frame < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": field 1 (frame) is ", f[0], ": must be >= 1"));
    }
    if (max_frame > 0 && row.frame > max_frame) {
      return absl::OutOfRangeError(absl::StrCat(where, ": field 1 (frame) is ", f[0],
                                                ": beyond the sequence's ", max_frame,
                                                " frames"));
    }
    if (row.box.width <= 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": field 5 (bb_width) is ", f[4], ": must be > 0"));
    }
    if (row.box.height <= 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": field 6 (bb_height) is ", f[5], ": must be > 0"));
    }
    if (style == 2) {
      if (f.size() < 9) {
        return absl::InvalidArgumentError(absl::StrCat(
            where, ": has ", f.size(), " fields: MOT16/17 ground truth needs 9 (class, visibility)"));
      }
      MOANA_ASSIGN_OR_RETURN(row.class_id, ParseInteger(where, 8, "class", f[7]));
      MOANA_ASSIGN_OR_RETURN(row.visibility, ParseNumber(where, 9, "visibility", f[8]));
    } else {
      double w[3] = {-1, -1, -1};
      static constexpr const char* kNames[3] = {"x", "y", "z"};
      for (size_t k = 0; k < 3 && 7 + k < f.size(); ++k) {
        MOANA_ASSIGN_OR_RETURN(w[k], ParseNumber(where, static_cast<int>(8 + k), kNames[k],
                                                 f[7 + k]));
      }
      if (f.size() >= 9 && !(w[0] == -1 && w[1] == -1)) {
        row.world_x = w[0];
        row.world_y = w[1];
        if (f.size() >= 10) row.world_z = w[2];
      }
    }
    if (kind == MotFileKind::kResult && row.id < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": field 2 (id) is ", f[1], ": result ids must be >= 1"));
    }
    if (kind != MotFileKind::kDetections && !seen.insert({row.frame, row.id}).second) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": field 2 (id) is ", f[1],
                                                     ": id appears twice in frame ", row.frame));
    }
    rows.push_back(std::move(row));
  }
  if (in.bad()) return absl::DataLossError(absl::StrCat(path, ": read error"));
  return rows;
}

}  // namespace

absl::StatusOr<SeqInfo> ReadSeqInfo(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": no such file"));
  std::map<std::string, std::string> kv;
  std::map<std::string, int> key_line;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::string t = Trim(line);
    if (t.empty() || t[0] == '[' || t[0] == ';' || t[0] == '#') continue;
    const size_t eq = t.find('=');
    if (eq == std::string::npos) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", line_no, ": expected key=value, got '", t, "'"));
    }
    const std::string key = Trim(t.substr(0, eq));
    kv[key] = Trim(t.substr(eq + 1));
    key_line[key] = line_no;
  }
  SeqInfo info;
  if (auto it = kv.find("name"); it != kv.end()) info.name = it->second;
  if (auto it = kv.find("imDir"); it != kv.end() && !it->second.empty()) info.im_dir = it->second;
  if (auto it = kv.find("imExt"); it != kv.end() && !it->second.empty()) info.im_ext = it->second;
  auto positive = [&](const char* key, bool integer) -> absl::StatusOr<double> {
    auto it = kv.find(key);
    if (it == kv.end()) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": key ", key, " is missing"));
    }
    const std::string where = absl::StrCat(path, ":", key_line[key], ": key ", key);
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(it->second.c_str(), &end);
    if (it->second.empty() || *end != '\0' || errno != 0 || !std::isfinite(v) || v <= 0 ||
        (integer && v != std::floor(v)) || v > 2e9) {
      return absl::InvalidArgumentError(absl::StrCat(where, " is '", it->second, "': must be a ",
                                                     integer ? "positive integer"
                                                             : "positive number"));
    }
    return v;
  };
  MOANA_ASSIGN_OR_RETURN(info.frame_rate, positive("frameRate", false));
  MOANA_ASSIGN_OR_RETURN(const double len, positive("seqLength", true));
  MOANA_ASSIGN_OR_RETURN(const double w, positive("imWidth", true));
  MOANA_ASSIGN_OR_RETURN(const double h, positive("imHeight", true));
  info.seq_length = static_cast<int>(len);
  info.im_width = static_cast<int>(w);
  info.im_height = static_cast<int>(h);
  return info;
}

absl::Status WriteSeqInfo(const std::string& path, const SeqInfo& info) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot be written"));
  out << "[Sequence]\n"
      << "name=" << info.name << "\n"
      << "imDir=" << info.im_dir << "\n"
      << "frameRate=" << absl::StrFormat("%g", info.frame_rate) << "\n"
      << "seqLength=" << info.seq_length << "\n"
      << "imWidth=" << info.im_width << "\n"
      << "imHeight=" << info.im_height << "\n"
      << "imExt=" << info.im_ext << "\n";
  out.close();
  if (!out) return absl::DataLossError(absl::StrCat(path, ": write failed"));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<MotRow>> ReadMotFile(const std::string& path, MotFileKind kind) {
  return ReadMotFileImpl(path, kind, /*max_frame=*/0);
}

absl::StatusOr<std::vector<MotRow>> ReadMotFile(const std::string& path, MotFileKind kind,
                                                int max_frame) {
  return ReadMotFileImpl(path, kind, max_frame);
}

absl::Status WriteMotFile(const std::string& path, const std::vector<MotRow>& rows) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot be written"));
  bool ok = true;
  for (const MotRow& r : rows) {
    const bool world = r.world_x.has_value() && r.world_y.has_value();
    const int n = std::fprintf(f, "%d,%d,%.2f,%.2f,%.2f,%.2f,%.4f,%.4f,%.4f,%.4f\n", r.frame, r.id,
                               r.box.left, r.box.top, r.box.width, r.box.height, r.conf,
                               world ? *r.world_x : -1.0, world ? *r.world_y : -1.0,
                               world ? r.world_z.value_or(0.0) : -1.0);
    if (n < 0) ok = false;
  }
  if (std::fclose(f) != 0) ok = false;
  if (!ok) return absl::DataLossError(absl::StrCat(path, ": write failed"));
  return absl::OkStatus();
}

std::map<int, std::vector<MotRow>> GroupByFrame(const std::vector<MotRow>& rows) {
  std::map<int, std::vector<MotRow>> out;
  int max_frame = 0;
  for (const MotRow& r : rows) max_frame = std::max(max_frame, r.frame);
  for (int t = 1; t <= max_frame; ++t) out[t];
  for (const MotRow& r : rows) out[r.frame].push_back(r);
  return out;
}

absl::StatusOr<Sequence> LoadSequence(const std::string& dir) {
  namespace fs = std::filesystem;
  Sequence seq;
  seq.dir = dir;
  const std::string ini = (fs::path(dir) / "seqinfo.ini").string();
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return absl::NotFoundError(absl::StrCat(dir, ": no such sequence folder"));
  }
  if (!fs::exists(ini, ec)) {
    return absl::InvalidArgumentError(
        absl::StrCat(dir, ": not a MOTChallenge sequence: seqinfo.ini is absent"));
  }
  MOANA_ASSIGN_OR_RETURN(seq.info, ReadSeqInfo(ini));
  const std::string det = (fs::path(dir) / "det" / "det.txt").string();
  if (fs::exists(det, ec)) {
    MOANA_ASSIGN_OR_RETURN(seq.detections,
                           ReadMotFile(det, MotFileKind::kDetections, seq.info.seq_length));
  }
  seq.has_images = fs::is_directory(fs::path(dir) / seq.info.im_dir, ec);
  const std::string gt = (fs::path(dir) / "gt" / "gt.txt").string();
  if (fs::exists(gt, ec)) seq.ground_truth_path = gt;
  return seq;
}

std::string FramePath(const Sequence& seq, int frame) {
  return (std::filesystem::path(seq.dir) / seq.info.im_dir /
          absl::StrCat(absl::StrFormat("%06d", frame), seq.info.im_ext))
      .string();
}

}  // namespace moana::core
