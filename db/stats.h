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

// One ground-truth row of a synthetic tree (the generator's objects.jsonl, read by the caller):
// the scripted behaviour of a cooperative label at its vehicle frame.
struct TruthMotion {
  std::string vehicle_frame, token;
  std::string behaviour;  // parked, stopped_at_signal, going_straight, moving_slowly, turning
  bool steady = false;    // same behaviour over the whole window and away from track ends
};

// The key frames' motion states against the scripted behaviour: a confusion table (rows the
// script, columns the rule) with each state's precision and recall, over every object with a
// truth row, over the steady ones and over the vehicles and riders (the classes a lane can
// queue); and the sequences per motion rule.
nlohmann::ordered_json motion_confusion(WorkDb& db, const std::vector<TruthMotion>& truth);
std::string format_motion_confusion(const nlohmann::ordered_json& table);

// Every failed check of every item's current version, one line each, in the words the re-ask
// prompt used ("answer_form: ..."): text ("{item} v{n}: {check}: {message}") or JSON Lines
// ({"item_id", "version_no", "layer", "draft_status", "check", "message"}).
std::string format_check_failures(WorkDb& db, bool jsonl);

}  // namespace covlm::db
