// `moana eval`: scores tracker results against MOTChallenge ground truth.
//
//   moana eval GT_DIR RESULT [--ground] [--json]
//   moana eval --seqs SEQ_DIR1,SEQ_DIR2 --results RES1,RES2 [--ground] [--json]
//   moana eval --seqs SEQ_DIR1,SEQ_DIR2 --results-dir DIR [--ground] [--json]
//
// GT_DIR / SEQ_DIR is a sequence folder (its gt/gt.txt is the truth; its
// seqinfo.ini, when present, gives the frame range); RESULT a tracker result
// file; with --results-dir, DIR/<sequence folder name>.txt. Prints a table
// (one row per sequence and a COMBINED row), or with --json one JSON object
// (see eval::ToJson). --iou T and --dist-m D change the thresholds.
//
// Example:
//   const char* args[] = {"data/PETS09-S2L1", "out/PETS09-S2L1.txt", "--json"};
//   int rc = RunEvalCommand(3, args);
#ifndef MOANA_CORE_EVAL_EVAL_COMMAND_H_
#define MOANA_CORE_EVAL_EVAL_COMMAND_H_

#include <cstdio>
#include <string>

namespace moana::core::eval {

// argv excludes the program and "eval". Writes the report to `out` and
// errors to `err`. Returns 0 on success, 2 on bad usage or bad input (the
// message names the file and line), 1 on an internal failure.
int RunEvalCommand(int argc, const char* const* argv, std::FILE* out, std::FILE* err);
// The same with stdout / stderr.
int RunEvalCommand(int argc, const char* const* argv);

}  // namespace moana::core::eval

#endif  // MOANA_CORE_EVAL_EVAL_COMMAND_H_
