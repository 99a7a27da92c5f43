// Undoing a decision without deleting it: a retraction row names the decision (by uid) and who
// took it back when. Decisions stay append-only; the status of an item ignores retracted ones,
// so the reviewer's previous decision on the version (or none) counts again. Schema v7.
#pragma once

#include <string>
#include <vector>

#include "db/review_db.h"
#include "db/sqlite.h"

namespace covlm::db {

// Schema v7: the decision_retractions table.
void migrate_review_v7(Connection& c);

struct Retraction {
  std::string decision_uid, item_id, reviewer, retracted_at, source;
};

// Appends a retraction of the main-review decision `uid` in its own transaction. Only its own
// reviewer may retract it, once; audit decisions are not retracted (the audit's agreement
// figures count every blind verdict). Throws ReviewError naming what is wrong.
Retraction retract_decision(Connection& c, const std::string& uid, const std::string& reviewer,
                            const std::string& source = "window");
// Appends the retraction of a stored decision inside the caller's transaction, unless it has
// one; true when it was added. Throws ReviewError unless it is the decision's own reviewer on
// the decision's item, not an audit decision, and not before the decision was taken.
bool append_retraction(Connection& c, const Retraction& r);
// The retractions of an item's decisions ("" = every item), oldest first.
std::vector<Retraction> retractions(Connection& c, const std::string& item_id = "");

}  // namespace covlm::db
