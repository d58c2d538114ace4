// Reading and writing the MOTChallenge sequence layout:
//   SEQ/seqinfo.ini, SEQ/img1/000001.jpg ..., SEQ/det/det.txt, SEQ/gt/gt.txt
// and tracker result files. Rows are the benchmark's CSV:
//   frame, id, bb_left, bb_top, bb_width, bb_height, conf, x, y, z
// MOT15 (and 3DMOT2015) put world coordinates in x, y (metres; -1 when
// absent); MOT16/17 ground truth uses columns 8 and 9 for class and
// visibility instead. Frames are 1-based.
//
// Every error names the file and, for a bad row, its 1-based line number and
// the offending field: "det.txt:17: field 5 (bb_width) is -3: must be > 0".
//
// Example:
//   MOANA_ASSIGN_OR_RETURN(SeqInfo info, ReadSeqInfo(dir + "/seqinfo.ini"));
//   MOANA_ASSIGN_OR_RETURN(std::vector<MotRow> dets,
//                          ReadMotFile(dir + "/det/det.txt", MotFileKind::kDetections));
#ifndef MOANA_CORE_MOT_MOT_IO_H_
#define MOANA_CORE_MOT_MOT_IO_H_

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace moana::core {

// The [Sequence] section of seqinfo.ini.
struct SeqInfo {
  std::string name;
  std::string im_dir = "img1";
  double frame_rate = 0;  // frames per second, > 0
  int seq_length = 0;     // number of frames, > 0
  int im_width = 0;
  int im_height = 0;
  std::string im_ext = ".jpg";
};

// Reads seqinfo.ini. NOT_FOUND when the file is missing; INVALID_ARGUMENT
// naming the key when a required key (frameRate, seqLength, imWidth,
// imHeight) is missing or not a positive number.
absl::StatusOr<SeqInfo> ReadSeqInfo(const std::string& path);
absl::Status WriteSeqInfo(const std::string& path, const SeqInfo& info);

enum class MotFileKind {
  kDetections,   // det.txt: id is -1, conf is the detector score
  kGroundTruth,  // gt.txt: conf 0 marks rows to ignore; MOT16/17 class+visibility
  kResult,       // a tracker's output: id >= 1
};

struct MotRow {
  int frame = 0;   // 1-based
  int id = -1;
  Box box;
  double conf = 1;
  // World coordinates in metres (MOT15 / 3DMOT2015 columns 8-10), present
  // when columns 8 and 9 are not both -1 (and the file is not MOT16/17 gt).
  std::optional<double> world_x;
  std::optional<double> world_y;
  std::optional<double> world_z;
  // MOT16/17 ground truth only: class (1 = pedestrian) and visibility ratio.
  int class_id = -1;
  double visibility = -1;
};

// Reads a MOT CSV file of the given kind. Accepts 6 to 10 comma- (or
// whitespace-) separated columns, blank lines, and CRLF. Rejects, naming file,
// line and field: non-numeric fields, NaN/inf, width or height <= 0, frame < 1,
// result ids < 1, the same id twice in one frame (results and gt).
// Rows are returned in file order.
absl::StatusOr<std::vector<MotRow>> ReadMotFile(const std::string& path, MotFileKind kind);
// As above, and also rejects (OUT_OF_RANGE, naming file and line) a row whose
// frame is beyond `max_frame` (the sequence's seqLength); max_frame <= 0
// disables the check.
absl::StatusOr<std::vector<MotRow>> ReadMotFile(const std::string& path, MotFileKind kind,
                                                int max_frame);

// Writes rows in the benchmark's 10-column format with fixed precision, so the
// same rows always give the same bytes:
//   "%d,%d,%.2f,%.2f,%.2f,%.2f,%.4f,%.4f,%.4f,%.4f\n"
// with -1 for absent world coordinates. Rows are written in the given order.
absl::Status WriteMotFile(const std::string& path, const std::vector<MotRow>& rows);

// Groups rows by frame (1..seq_length); frames with no rows map to empty.
std::map<int, std::vector<MotRow>> GroupByFrame(const std::vector<MotRow>& rows);

// A sequence folder, loaded: its info, its detections (empty when det/det.txt
// is absent) and where its frames and ground truth are.
struct Sequence {
  std::string dir;
  SeqInfo info;
  std::vector<MotRow> detections;
  bool has_images = false;        // img1/ exists (frames may still be missing)
  std::string ground_truth_path;  // empty when gt/gt.txt is absent
};

// Loads SEQ_DIR. When seqinfo.ini is absent, INVALID_ARGUMENT saying so.
// Detections outside [1, seq_length] are an error naming det.txt and the line.
absl::StatusOr<Sequence> LoadSequence(const std::string& dir);

// Path of frame `frame` (1-based): DIR/img1/000001.jpg.
std::string FramePath(const Sequence& seq, int frame);

}  // namespace moana::core

#endif  // MOANA_CORE_MOT_MOT_IO_H_
