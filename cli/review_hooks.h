// The review commands that live in their own files: the window and the sheets (GL).
#pragma once

#include <string>
#include <vector>

#include "db/sqlite.h"

namespace covlm::cli {

int RunReviewWindow(int argc, char** argv);
int RunReviewSheets(int argc, char** argv);

}  // namespace covlm::cli
