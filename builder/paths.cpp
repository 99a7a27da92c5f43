#include "builder/paths.h"

#include <cstdlib>

#ifndef COVLM_DEFAULT_TEMPLATES_DIR
#error "COVLM_DEFAULT_TEMPLATES_DIR must be defined by the build"
#endif

namespace covlm {

std::filesystem::path templates_dir() {
  if (const char* env = std::getenv("COVLM_TEMPLATES"); env && *env) return env;
  return COVLM_DEFAULT_TEMPLATES_DIR;
}

}  // namespace covlm
