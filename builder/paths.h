// Where the toolkit finds its data files (templates, rules, the official split).
#pragma once

#include <filesystem>

namespace covlm {

// $COVLM_TEMPLATES if set, else the templates/ folder of the source tree this binary was built
// from. Commands that take --templates override both.
std::filesystem::path templates_dir();

}  // namespace covlm
