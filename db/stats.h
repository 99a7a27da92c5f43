// The paper's kinds of figures for a work database (Section 3; Appendix A's validation table
// and evidence statistics), computed with SQL over the rule layers.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "db/work_db.h"

namespace covlm::db {

// Sorted keys and fixed structure, so the same database gives the same JSON.
nlohmann::ordered_json rule_layer_stats(WorkDb& db);
std::string format_rule_layer_stats(const nlohmann::ordered_json& stats);

// Every failed check of every item's current version, one line each, in the words the re-ask
// prompt used ("answer_form: ..."): text ("{item} v{n}: {check}: {message}") or JSON Lines
// ({"item_id", "version_no", "layer", "draft_status", "check", "message"}).
std::string format_check_failures(WorkDb& db, bool jsonl);

}  // namespace covlm::db
