// `moana synth`: the command-line front of synth.h. Renders a synthetic
// MOTChallenge sequence from a preset, with flags overriding its options.
//
//   moana synth OUT_DIR [--preset pets] [--seed N] [--frames N] [--people N]
//               [--width W] [--height H] [--fps F] [--name NAME]
//               [--no-images] [--motion-blur] [--overwrite] [--quiet]
//   moana synth --list-presets
//
// Example (from the tool's main):
//   if (command == "synth") return moana::core::RunSynthCommand(argc - 2, argv + 2);
#ifndef MOANA_CORE_SYNTH_SYNTH_COMMAND_H_
#define MOANA_CORE_SYNTH_SYNTH_COMMAND_H_

namespace moana::core {

// argv holds the arguments after "synth" (no program name). Returns the exit
// code: 0 on success, 2 for bad input (unknown flag or preset, bad value,
// non-empty OUT_DIR without --overwrite), 1 when writing fails. Messages go to
// stderr; a one-line summary of what was written goes to stdout.
int RunSynthCommand(int argc, const char* const* argv);

}  // namespace moana::core

#endif  // MOANA_CORE_SYNTH_SYNTH_COMMAND_H_
