// The offline `moana` tool. Subcommands are filled in by their modules.
#include <cstdio>
#include <cstring>

int main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0) {
    std::fprintf(stderr, "usage: moana <track|eval|synth|calibrate> ...\n");
    return argc < 2 ? 2 : 0;
  }
  std::fprintf(stderr, "moana: unknown command '%s'\n", argv[1]);
  return 2;
}
