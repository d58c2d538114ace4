// The offline `moana` tool: track | eval | synth | calibrate.
#include <cstdio>
#include <cstring>
#include <string>

#include "core/cli/calibrate_command.h"
#include "core/cli/track_command.h"
#include "core/eval/eval_command.h"
#include "core/synth/synth_command.h"
#include "moana/version.h"

namespace {

void Usage() {
  std::fprintf(stderr,
               "usage: moana <command> [args]   (moana --version: the version)\n"
               "  track SEQ_DIR -o RESULT.txt [options]   track a MOTChallenge sequence offline\n"
               "  eval GT_DIR RESULT [--ground] [--json]  score a result (CLEAR MOT, IDF1, HOTA)\n"
               "  synth OUT_DIR --preset NAME             render a synthetic sequence\n"
               "  calibrate SEQ_DIR -o CAMERA.txt         self-calibrate the camera (moana-camera v1)\n"
               "run 'moana <command> --help' for its options\n");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 2 && std::strcmp(argv[1], "--version") == 0) {
    std::printf("moana %s\n", MOANA_VERSION);
    return 0;
  }
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "help") == 0) {
    Usage();
    return argc < 2 ? 2 : 0;
  }
  const std::string command = argv[1];
  const int sub_argc = argc - 2;
  const char* const* sub_argv = argv + 2;
  if (command == "track") return moana::cli::RunTrackCommand(sub_argc, sub_argv);
  if (command == "eval") return moana::core::eval::RunEvalCommand(sub_argc, sub_argv);
  if (command == "synth") return moana::core::RunSynthCommand(sub_argc, sub_argv);
  if (command == "calibrate") return moana::cli::RunCalibrateCommand(sub_argc, sub_argv);
  std::fprintf(stderr, "moana: unknown command '%s'\n", command.c_str());
  Usage();
  return 2;
}
