// The review commands that live in their own files: the window and the sheets (GL), and the
// audit's membership check.
#pragma once

#include <string>
#include <vector>

#include "db/sqlite.h"

namespace covlm::cli {

int RunReviewWindow(int argc, char** argv);
int RunReviewSheets(int argc, char** argv);
// Audit decisions are for the items of the current audit sample only; throws naming the first
// item that is not in it.
void check_audit_items(db::Connection& c, const std::vector<std::string>& items);

}  // namespace covlm::cli
