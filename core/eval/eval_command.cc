#include "core/eval/eval_command.h"

#include <filesystem>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/args.h"
#include "core/common/status_macros.h"
#include "core/eval/mot_metrics.h"
#include "core/mot/mot_io.h"

namespace moana::core::eval {
namespace {

namespace fs = std::filesystem;

constexpr char kUsage[] =
    "usage: moana eval GT_DIR RESULT [--ground] [--json] [--iou 0.5] [--dist-m 1.0]\n"
    "       moana eval --seqs DIR1,DIR2 (--results RES1,RES2 | --results-dir DIR)\n"
    "                  [--ground] [--json] [--iou 0.5] [--dist-m 1.0]\n";

std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  for (absl::string_view part : absl::StrSplit(s, ',', absl::SkipEmpty())) {
    out.emplace_back(part);
  }
  return out;
}

std::string SequenceName(const std::string& dir) {
  fs::path p(dir);
  if (p.filename().empty()) p = p.parent_path();
  return p.filename().string();
}

absl::StatusOr<SequenceMetrics> EvaluateFiles(const std::string& seq_dir,
                                              const std::string& result_path,
                                              EvalOptions options) {
  const std::string gt_path = (fs::path(seq_dir) / "gt" / "gt.txt").string();
  const std::string ini = (fs::path(seq_dir) / "seqinfo.ini").string();
  std::error_code ec;
  if (!fs::is_directory(seq_dir, ec)) {
    return absl::NotFoundError(absl::StrCat(seq_dir, ": no such sequence folder"));
  }
  if (fs::exists(ini, ec)) {
    MOANA_ASSIGN_OR_RETURN(const SeqInfo info, ReadSeqInfo(ini));
    options.seq_length = info.seq_length;
  }
  if (!fs::exists(gt_path, ec)) {
    return absl::NotFoundError(absl::StrCat(gt_path, ": no such file (ground truth)"));
  }
  MOANA_ASSIGN_OR_RETURN(const std::vector<MotRow> gt,
                         ReadMotFile(gt_path, MotFileKind::kGroundTruth, options.seq_length));
  if (options.seq_length == 0) {
    for (const MotRow& r : gt) options.seq_length = std::max(options.seq_length, r.frame);
  }
  if (fs::is_directory(result_path, ec)) {
    return absl::InvalidArgumentError(absl::StrCat(result_path, ": is a folder, not a result file"));
  }
  MOANA_ASSIGN_OR_RETURN(const std::vector<MotRow> res,
                         ReadMotFile(result_path, MotFileKind::kResult, options.seq_length));
  absl::StatusOr<SequenceMetrics> m = EvaluateSequence(gt, res, options);
  if (!m.ok()) {
    // EvaluateSequence says "ground truth ..." or "result ...": add the file.
    const std::string msg(m.status().message());
    const std::string& file = msg.rfind("result", 0) == 0 ? result_path : gt_path;
    return absl::Status(m.status().code(), absl::StrCat(file, ": ", msg));
  }
  return m;
}

int Run(int argc, const char* const* argv, std::FILE* out, std::FILE* err) {
  common::Args args;
  if (absl::Status s = args.Parse(argc, argv, {"ground", "json", "help"}); !s.ok()) {
    std::fprintf(err, "moana eval: %s\n%s", std::string(s.message()).c_str(), kUsage);
    return 2;
  }
  if (args.GetBool("help")) {
    std::fprintf(out, "%s", kUsage);
    return 0;
  }
  EvalOptions options;
  options.ground_plane = args.GetBool("ground");
  const bool json = args.GetBool("json");
  absl::StatusOr<double> iou = args.GetDouble("iou", options.iou_threshold);
  absl::StatusOr<double> dist = args.GetDouble("dist-m", options.ground_threshold_m);
  const std::string seqs_flag = args.GetString("seqs", "");
  const std::string results_flag = args.GetString("results", "");
  const std::string results_dir = args.GetString("results-dir", "");
  absl::Status status = args.CheckAllUsed();
  if (status.ok() && !iou.ok()) status = iou.status();
  if (status.ok() && !dist.ok()) status = dist.status();
  if (status.ok()) {
    options.iou_threshold = *iou;
    options.ground_threshold_m = *dist;
    status = options.Validate();
  }
  std::vector<std::string> seqs, results;
  if (status.ok()) {
    const auto& pos = args.positionals();
    if (!seqs_flag.empty() || !results_flag.empty() || !results_dir.empty()) {
      seqs = SplitList(seqs_flag);
      if (!pos.empty()) {
        status = absl::InvalidArgumentError("positional arguments cannot be mixed with --seqs");
      } else if (seqs.empty()) {
        status = absl::InvalidArgumentError("--seqs is required with --results/--results-dir");
      } else if (!results_flag.empty() && !results_dir.empty()) {
        status = absl::InvalidArgumentError("give --results or --results-dir, not both");
      } else if (!results_dir.empty()) {
        for (const std::string& s : seqs) {
          results.push_back((fs::path(results_dir) / (SequenceName(s) + ".txt")).string());
        }
      } else {
        results = SplitList(results_flag);
        if (results.size() != seqs.size()) {
          status = absl::InvalidArgumentError(
              absl::StrCat("--seqs names ", seqs.size(), " sequences but --results ",
                           results.size(), " files"));
        }
      }
    } else if (pos.size() == 2) {
      seqs = {pos[0]};
      results = {pos[1]};
    } else {
      status = absl::InvalidArgumentError(
          absl::StrCat("expected GT_DIR and RESULT, got ", pos.size(), " arguments"));
    }
  }
  if (!status.ok()) {
    std::fprintf(err, "moana eval: %s\n%s", std::string(status.message()).c_str(), kUsage);
    return 2;
  }
  std::vector<std::string> names;
  std::vector<SequenceMetrics> metrics;
  for (size_t i = 0; i < seqs.size(); ++i) {
    absl::StatusOr<SequenceMetrics> m = EvaluateFiles(seqs[i], results[i], options);
    if (!m.ok()) {
      std::fprintf(err, "moana eval: %s\n", std::string(m.status().message()).c_str());
      return 2;
    }
    names.push_back(SequenceName(seqs[i]));
    metrics.push_back(*std::move(m));
  }
  const SequenceMetrics combined = Combine(metrics);
  if (json) {
    std::fputs(ToJson(names, metrics, combined, options.ground_plane).c_str(), out);
  } else {
    std::vector<std::string> table_names = names;
    std::vector<SequenceMetrics> table_metrics = metrics;
    table_names.push_back("COMBINED");
    table_metrics.push_back(combined);
    std::fprintf(out, "%s evaluation (%s)\n", options.ground_plane ? "Ground-plane" : "2D",
                 options.ground_plane
                     ? absl::StrCat("distance < ", options.ground_threshold_m, " m").c_str()
                     : absl::StrCat("IoU >= ", options.iou_threshold).c_str());
    std::fputs(FormatTable(table_names, table_metrics).c_str(), out);
  }
  std::fflush(out);
  return 0;
}

}  // namespace

int RunEvalCommand(int argc, const char* const* argv, std::FILE* out, std::FILE* err) {
  try {
    return Run(argc, argv, out, err);
  } catch (const std::exception& e) {
    std::fprintf(err, "moana eval: internal error: %s\n", e.what());
    return 1;
  }
}

int RunEvalCommand(int argc, const char* const* argv) {
  return RunEvalCommand(argc, argv, stdout, stderr);
}

}  // namespace moana::core::eval
