#include <cstdio>

#include "cli/commands.h"

namespace covlm::cli {
int RunInspect(int, char**) {
  std::fprintf(stderr, "inspect: not yet built\n");
  return 1;
}
}  // namespace covlm::cli
