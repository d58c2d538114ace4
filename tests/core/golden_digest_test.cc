// Byte-exact golden digests: the result files (core::WriteMotFile of
// cli::TrackSequence) of the `ci` synth preset, seeds 1 and 2, pinned as
// 64-bit FNV-1a digests for full MOANA (the tuned profile), motion-only, the
// paper profile, and full MOANA on each appearance kernel the CPU has.
//
// Why: a refactoring that must not change the output (the options table,
// proto mapping, dead code removal) is checked here, to the byte, not by
// floors of the scores. A change that means to alter the output re-measures
// the digests and says why in its commit.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "core/appearance/appearance_kernels.h"
#include "core/cli/track_command.h"
#include "core/synth/synth.h"
#include "tests/testing/render_once.h"
#include "tests/testing/status_matchers.h"

namespace moana {
namespace {

namespace fs = std::filesystem;
using core::appearance_internal::Kernel;

// Measured at 589524b (main, before the options table), Release build, on
// the AVX-512 machine; the scalar and AVX2 kernels gave the same bytes.
// Re-pinned for the reach (session 5) and for the edge-exit rule (session 6:
// with --edge-exit 0 the tree still writes the previous digests, checked
// with moana track). On
// seed 1 full MOANA and motion-only write the same file (no target needs
// its appearance there); seed 2 tells them apart.
struct Digests {
  uint64_t seed1, seed2;
};
constexpr Digests kFull = {0x537394eb0d403ae7ULL, 0xf021ae568520bb39ULL};
constexpr Digests kMotion = {0x537394eb0d403ae7ULL, 0x81b4e15f6eacb993ULL};
constexpr Digests kPaper = {0x78edc1d0401e98cdULL, 0xb596a4a1dc982f1dULL};

uint64_t Fnv1a64(const std::string& bytes) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}

// Renders the ci preset with `seed` once per test binary run.
std::string SynthDir(int seed) {
  const std::string dir =
      std::string(MOANA_TEST_TMPDIR) + "/golden_digest/ci-" + std::to_string(seed);
  auto options = core::SynthPreset("ci");
  EXPECT_TRUE(options.ok());
  options->seed = static_cast<uint64_t>(seed);
  const absl::Status st = testing::RenderOnce(*options, dir);
  EXPECT_TRUE(st.ok()) << st;
  return dir;
}

// The bytes `moana track` writes for the sequence rendered with `seed`.
std::string ResultBytes(int seed, core::TrackerOptions options) {
  auto seq = core::LoadSequence(SynthDir(seed));
  EXPECT_TRUE(seq.ok()) << seq.status();
  if (!seq.ok()) return "";
  std::string how;
  auto camera = cli::ChooseCamera(*seq, "", &how);
  EXPECT_TRUE(camera.ok()) << camera.status();
  if (!camera.ok()) return "";
  options.frame_rate_hz = seq->info.frame_rate;
  auto run = cli::TrackSequence(*seq, options, *camera, options.use_appearance, false);
  EXPECT_TRUE(run.ok()) << run.status();
  if (!run.ok()) return "";
  const std::string path = std::string(MOANA_TEST_TMPDIR) + "/golden_digest/" +
                           ::testing::UnitTest::GetInstance()->current_test_info()->name() +
                           "-" + std::to_string(seed) + ".txt";
  EXPECT_OK(core::WriteMotFile(path, run->rows));
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

void ExpectDigests(const core::TrackerOptions& options, const Digests& want) {
  const std::string a = ResultBytes(1, options);
  const std::string b = ResultBytes(2, options);
  ASSERT_FALSE(a.empty());
  ASSERT_FALSE(b.empty());
  std::printf("measured digests: {0x%016llxULL, 0x%016llxULL}\n",
              static_cast<unsigned long long>(Fnv1a64(a)),
              static_cast<unsigned long long>(Fnv1a64(b)));
  EXPECT_EQ(Fnv1a64(a), want.seed1) << "seed 1";
  EXPECT_EQ(Fnv1a64(b), want.seed2) << "seed 2";
}

core::TrackerOptions MotionOnly() {
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  o.use_appearance = false;
  return o;
}

TEST(GoldenDigestTest, FullMoanaWritesThePinnedBytes) {
  ExpectDigests(core::TrackerOptions::Tuned(), kFull);
}

TEST(GoldenDigestTest, MotionOnlyWritesThePinnedBytes) { ExpectDigests(MotionOnly(), kMotion); }

TEST(GoldenDigestTest, PaperProfileWritesThePinnedBytes) {
  ExpectDigests(core::TrackerOptions(), kPaper);
}

// Every appearance kernel gives the same integers (appearance_kernels.h), so
// each forced path must write the full profile's bytes.
void ExpectKernelWritesFullDigests(Kernel kernel) {
  if (!core::appearance_internal::KernelSupported(kernel)) {
    GTEST_SKIP() << "this CPU has no " << core::appearance_internal::KernelName(kernel)
                 << " kernel";
  }
  core::appearance_internal::SetKernelForTesting(kernel);
  ExpectDigests(core::TrackerOptions::Tuned(), kFull);
  core::appearance_internal::SetKernelForTesting(std::nullopt);
}

TEST(GoldenDigestTest, ScalarKernelWritesTheFullProfileBytes) {
  ExpectKernelWritesFullDigests(Kernel::kScalar);
}

TEST(GoldenDigestTest, Avx2KernelWritesTheFullProfileBytes) {
  ExpectKernelWritesFullDigests(Kernel::kAvx2);
}

TEST(GoldenDigestTest, Avx512KernelWritesTheFullProfileBytes) {
  ExpectKernelWritesFullDigests(Kernel::kAvx512);
}

}  // namespace
}  // namespace moana
