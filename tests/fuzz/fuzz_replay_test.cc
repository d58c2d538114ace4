// The GoogleTest driver of one fuzz target (built once per target, with
// MOANA_FUZZ_SUITE, MOANA_FUZZ_CORPUS_DIR and MOANA_FUZZ_OUT_DIR defined):
// runs LLVMFuzzerTestOneInput on every seed of the target's corpus folder,
// then on inputs mutated from them by a fixed-seed generator, so that any
// compiler runs the same inputs in ctest and a failure reproduces. A broken
// contract aborts inside the target; the input that was running is then
// written to MOANA_FUZZ_OUT_DIR/<suite>-crash.bin (replay it with the
// libFuzzer binary, or with MOANA_FUZZ_INPUT=<file> and this test). An
// exception escaping the target fails the test.
//
// MOANA_FUZZ_ITERATIONS overrides the number of mutated inputs (default
// kDefaultIterations) for a longer run.
#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/common/random.h"
#include "gtest/gtest.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

constexpr int kDefaultIterations = 3000;
constexpr size_t kMaxInputBytes = 1 << 16;
#define MOANA_FUZZ_STR2(x) #x
#define MOANA_FUZZ_STR(x) MOANA_FUZZ_STR2(x)
const char kSuite[] = MOANA_FUZZ_STR(MOANA_FUZZ_SUITE);

// The input being run, for the crash handler.
const std::string* g_current = nullptr;
char g_crash_path[4096];

void OnCrash(int sig) {
  if (g_current != nullptr) {
    const int fd = open(g_crash_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      (void)!write(fd, g_current->data(), g_current->size());
      close(fd);
      static const char kMsg[] = "fuzz replay: the failing input was written to ";
      (void)!write(STDERR_FILENO, kMsg, sizeof(kMsg) - 1);
      (void)!write(STDERR_FILENO, g_crash_path, strlen(g_crash_path));
      (void)!write(STDERR_FILENO, "\n", 1);
    }
  }
  signal(sig, SIG_DFL);
  raise(sig);
}

std::string ReadFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Seeds (every file of the corpus folder, by name) and dictionary tokens
// (<corpus>.dict, libFuzzer's format, which the libFuzzer runs use too).
struct Corpus {
  std::vector<std::string> seeds;
  std::vector<std::string> tokens;
};

// One token of a libFuzzer dictionary line: [name=]"text" with \\, \" and
// \xHH escapes; empty for a comment, a blank or a malformed line.
std::string DictionaryToken(const std::string& line) {
  const size_t open = line.find('"');
  const size_t close = line.rfind('"');
  if (line.empty() || line[0] == '#' || open == std::string::npos || close <= open) return "";
  std::string out;
  for (size_t i = open + 1; i < close; ++i) {
    if (line[i] != '\\' || i + 1 >= close) {
      out.push_back(line[i]);
    } else if (line[i + 1] == 'x' && i + 3 < close) {
      out.push_back(static_cast<char>(std::stoi(line.substr(i + 2, 2), nullptr, 16)));
      i += 3;
    } else {
      out.push_back(line[++i]);
    }
  }
  return out;
}

Corpus LoadCorpus(const std::string& dir) {
  Corpus c;
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    if (e.is_regular_file()) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  for (const auto& f : files) c.seeds.push_back(ReadFile(f));
  std::ifstream dict(dir + ".dict");
  std::string line;
  while (std::getline(dict, line)) {
    std::string token = DictionaryToken(line);
    if (!token.empty()) c.tokens.push_back(std::move(token));
  }
  return c;
}

// One mutation of `s`, chosen by `rng`.
void MutateOnce(std::string& s, const Corpus& corpus, moana::common::Rng& rng) {
  static const char kBytes[] = {0, '\xff', 0x7f, '\x80', '0', '1', '9', '-', '.', 'e', ',',
                                '\n', ' ', '=', '<', '>', '"', '#', '\r', '\t'};
  static const int64_t kInts[] = {0, -1, 1, 2, 127, 128, 255, 256, 65535, 65536,
                                  INT32_MAX, INT32_MIN, INT64_MAX, INT64_MIN, 1000000};
  auto pos = [&](size_t n) { return n == 0 ? 0 : static_cast<size_t>(rng.Next() % n); };
  switch (rng.Next() % 10) {
    case 0:  // flip one bit
      if (!s.empty()) s[pos(s.size())] ^= static_cast<char>(1u << (rng.Next() % 8));
      break;
    case 1:  // an interesting byte
      if (!s.empty()) s[pos(s.size())] = kBytes[rng.Next() % sizeof(kBytes)];
      break;
    case 2:  // insert random bytes
      s.insert(pos(s.size() + 1), std::string(1 + rng.Next() % 4, static_cast<char>(rng.Next())));
      break;
    case 3: {  // erase a range
      if (s.empty()) break;
      const size_t at = pos(s.size());
      s.erase(at, 1 + rng.Next() % std::min<size_t>(16, s.size() - at));
      break;
    }
    case 4: {  // copy a range elsewhere
      if (s.empty()) break;
      const size_t from = pos(s.size());
      const std::string piece = s.substr(from, 1 + rng.Next() % 32);
      s.insert(pos(s.size() + 1), piece);
      break;
    }
    case 5: {  // splice with another seed
      const std::string& other = corpus.seeds[rng.Next() % corpus.seeds.size()];
      s = s.substr(0, pos(s.size() + 1)) + other.substr(pos(other.size() + 1));
      break;
    }
    case 6: {  // an interesting integer, little-endian, 4 or 8 bytes
      const size_t width = rng.Next() % 2 ? 4 : 8;
      if (s.size() < width) break;
      const int64_t v = kInts[rng.Next() % (sizeof(kInts) / sizeof(kInts[0]))];
      const size_t at = pos(s.size() - width + 1);
      for (size_t i = 0; i < width; ++i) s[at + i] = static_cast<char>((v >> (8 * i)) & 0xff);
      break;
    }
    case 7: {  // an interesting number as text
      const int64_t v = kInts[rng.Next() % (sizeof(kInts) / sizeof(kInts[0]))];
      s.insert(pos(s.size() + 1), std::to_string(v));
      break;
    }
    case 8:  // a dictionary token
      if (!corpus.tokens.empty()) {
        s.insert(pos(s.size() + 1), corpus.tokens[rng.Next() % corpus.tokens.size()]);
      }
      break;
    default:  // truncate
      s.resize(pos(s.size() + 1));
      break;
  }
}

void SaveFailingInput(const std::string& input) {
  std::ofstream(g_crash_path, std::ios::binary) << input;
}

void RunOne(const std::string& input, const std::string& what) {
  g_current = &input;
  try {
    LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(input.data()), input.size());
  } catch (const std::exception& e) {
    SaveFailingInput(input);
    ADD_FAILURE() << what << ": an exception escaped: " << e.what() << " (input in "
                  << g_crash_path << ")";
  } catch (...) {
    SaveFailingInput(input);
    ADD_FAILURE() << what << ": an exception escaped (input in " << g_crash_path << ")";
  }
  g_current = nullptr;
}

TEST(MOANA_FUZZ_SUITE, SeedsAndMutatedInputsKeepTheContract) {
  std::filesystem::create_directories(MOANA_FUZZ_OUT_DIR);
  snprintf(g_crash_path, sizeof(g_crash_path), "%s/%s-crash.bin", MOANA_FUZZ_OUT_DIR, kSuite);
  for (int sig : {SIGABRT, SIGSEGV, SIGBUS, SIGFPE, SIGILL}) signal(sig, OnCrash);

  if (const char* one = std::getenv("MOANA_FUZZ_INPUT"); one != nullptr && *one != '\0') {
    RunOne(ReadFile(one), one);
    return;
  }
  const Corpus corpus = LoadCorpus(MOANA_FUZZ_CORPUS_DIR);
  ASSERT_FALSE(corpus.seeds.empty()) << "no seeds in " << MOANA_FUZZ_CORPUS_DIR;
  for (size_t i = 0; i < corpus.seeds.size(); ++i) {
    RunOne(corpus.seeds[i], "seed " + std::to_string(i));
  }
  int iterations = kDefaultIterations;
  if (const char* n = std::getenv("MOANA_FUZZ_ITERATIONS"); n != nullptr && *n != '\0') {
    iterations = std::atoi(n);
  }
  moana::common::Rng rng(0x6675'7a7a);  // "fuzz": the same inputs on every run
  for (int i = 0; i < iterations && !::testing::Test::HasFailure(); ++i) {
    std::string input = corpus.seeds[rng.Next() % corpus.seeds.size()];
    const int stacked = 1 + static_cast<int>(rng.Next() % 4);
    for (int k = 0; k < stacked; ++k) MutateOnce(input, corpus, rng);
    if (input.size() > kMaxInputBytes) input.resize(kMaxInputBytes);
    RunOne(input, "mutated input " + std::to_string(i));
  }
}

}  // namespace
