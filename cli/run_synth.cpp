#include <cstdio>

#include "cli/commands.h"

namespace covlm::cli {
int RunSynth(int, char**) {
  std::fprintf(stderr, "synth: not yet built\n");
  return 1;
}
}  // namespace covlm::cli
