// An item's history for its sheet: every version (how it was made: drafted, corrected,
// regenerated; by whom) and every main-review decision (reviewer, time, verdict, categories,
// note), retracted ones marked. Never for the blind audit, which must not see other verdicts.
#pragma once

#include <string>
#include <vector>

#include "db/sqlite.h"
#include "review/sheet/sheet.h"

namespace covlm::review {

std::vector<SheetHistoryEntry> item_history(db::Connection& c, const std::string& item_id);

}  // namespace covlm::review
