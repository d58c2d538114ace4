#include "core/synth/synth_command.h"

#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/common/args.h"
#include "core/common/status_macros.h"
#include "core/synth/synth.h"

namespace moana::core {
namespace {

constexpr char kUsage[] =
    "usage: moana synth OUT_DIR [--preset NAME] [--seed N] [--frames N] [--people N]\n"
    "                   [--width W] [--height H] [--fps F] [--name NAME]\n"
    "                   [--score-model acf|probability|margin] [--score-floor S]\n"
    "                   [--jitter gaussian|grid] [--pan-deg-per-s D] [--pan-sweep-deg D]\n"
    "                   [--pan-sweep-period-s T] [--shake-px P]\n"
    "                   [--no-images] [--motion-blur] [--overwrite] [--quiet]\n"
    "       moana synth --list-presets\n"
    "A panning or shaking camera (--pan-*, --shake-px) writes no calib/camera.txt.\n";

void PrintPresets(const char* indent) {
  for (const std::string& name : SynthPresetNames()) {
    std::printf("%s%-10s %s\n", indent, name.c_str(), SynthPresetDescription(name).c_str());
  }
}

absl::Status GetIntInto(common::Args& args, const char* flag, int64_t lo, int64_t hi, int* out) {
  MOANA_ASSIGN_OR_RETURN(const int64_t v, args.GetInt(flag, *out));
  if (v < lo || v > hi) {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --", flag, " is ", v, ": must be in [", lo, ", ", hi, "]"));
  }
  *out = static_cast<int>(v);
  return absl::OkStatus();
}

struct Parsed {
  bool list = false;
  bool help = false;
  std::string out_dir;
  SynthOptions options;
};

absl::StatusOr<Parsed> Parse(int argc, const char* const* argv) {
  common::Args args;
  MOANA_RETURN_IF_ERROR(
      args.Parse(argc, argv, {"list-presets", "overwrite", "no-images", "motion-blur", "quiet", "help"}));
  Parsed p;
  p.help = args.GetBool("help");
  p.list = args.GetBool("list-presets");
  if (p.help || p.list) return p;
  MOANA_ASSIGN_OR_RETURN(p.options, SynthPreset(args.GetString("preset", "pets")));
  SynthOptions& o = p.options;
  MOANA_ASSIGN_OR_RETURN(const int64_t seed, args.GetInt("seed", 1));
  if (seed < 0) return absl::InvalidArgumentError(absl::StrCat("flag --seed is ", seed, ": must be >= 0"));
  o.seed = static_cast<uint64_t>(seed);
  constexpr int64_t kMax = std::numeric_limits<int>::max();
  MOANA_RETURN_IF_ERROR(GetIntInto(args, "frames", 1, kMax, &o.frames));
  MOANA_RETURN_IF_ERROR(GetIntInto(args, "people", 0, kMax, &o.people));
  MOANA_RETURN_IF_ERROR(GetIntInto(args, "width", 1, kMax, &o.width));
  MOANA_RETURN_IF_ERROR(GetIntInto(args, "height", 1, kMax, &o.height));
  MOANA_ASSIGN_OR_RETURN(o.fps, args.GetDouble("fps", o.fps));
  o.name = args.GetString("name", o.name);
  // Presets set these; a flag given overrides the preset's value.
  MOANA_ASSIGN_OR_RETURN(o.score_model,
                         ParseScoreModel(args.GetString("score-model", ScoreModelName(o.score_model))));
  MOANA_ASSIGN_OR_RETURN(o.score_floor, args.GetDouble("score-floor", o.score_floor));
  MOANA_ASSIGN_OR_RETURN(o.jitter_style,
                         ParseJitterStyle(args.GetString("jitter", JitterStyleName(o.jitter_style))));
  MOANA_ASSIGN_OR_RETURN(o.pan_deg_per_s, args.GetDouble("pan-deg-per-s", o.pan_deg_per_s));
  MOANA_ASSIGN_OR_RETURN(o.pan_sweep_deg, args.GetDouble("pan-sweep-deg", o.pan_sweep_deg));
  MOANA_ASSIGN_OR_RETURN(o.pan_sweep_period_s, args.GetDouble("pan-sweep-period-s", o.pan_sweep_period_s));
  MOANA_ASSIGN_OR_RETURN(o.shake_px, args.GetDouble("shake-px", o.shake_px));
  o.overwrite = args.GetBool("overwrite");
  o.write_images = !args.GetBool("no-images");
  if (args.GetBool("motion-blur")) o.motion_blur = true;
  o.show_progress = !args.GetBool("quiet");
  MOANA_RETURN_IF_ERROR(args.CheckAllUsed());
  if (args.positionals().size() != 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "expected exactly one OUT_DIR, got ", args.positionals().size(), " positional arguments"));
  }
  p.out_dir = args.positionals()[0];
  MOANA_RETURN_IF_ERROR(o.Validate());
  return p;
}

}  // namespace

int RunSynthCommand(int argc, const char* const* argv) {
  absl::StatusOr<Parsed> parsed = Parse(argc, argv);
  if (!parsed.ok()) {
    std::fprintf(stderr, "moana synth: %s\n%s", std::string(parsed.status().message()).c_str(), kUsage);
    return 2;
  }
  if (parsed->help) {
    std::fputs(kUsage, stdout);
    std::fputs("presets (--preset NAME, default pets):\n", stdout);
    PrintPresets("  ");
    return 0;
  }
  if (parsed->list) {
    PrintPresets("");
    return 0;
  }
  SynthSummary summary;
  const absl::Status status = GenerateSequence(parsed->options, parsed->out_dir, &summary);
  if (!status.ok()) {
    std::fprintf(stderr, "moana synth: %s\n", std::string(status.message()).c_str());
    return status.code() == absl::StatusCode::kInvalidArgument ||
                   status.code() == absl::StatusCode::kFailedPrecondition
               ? 2
               : 1;
  }
  const SynthOptions& o = parsed->options;
  std::printf("moana synth: wrote %s (%dx%d @ %g fps, %d frames, %d people, %zu gt rows, %zu detections)",
              parsed->out_dir.c_str(), o.width, o.height, o.fps, summary.frames, summary.people,
              summary.truth.size(), summary.detections.size());
  if (o.write_images && summary.frames > 0) {
    std::printf(", %.2f ms per frame rendered", 1000.0 * summary.render_seconds / summary.frames);
  }
  std::printf("\n");
  return 0;
}

}  // namespace moana::core
