// The human review (docs/review.md): reviewers, the paper's six issue categories,
// append-only decisions on item versions, corrections and regeneration requests, the derived
// status of every item, and merging a reviewer's copy back (work-database schema v4).
//
// Status of an item, from its current version (highest version number):
//   pending       no decision on the current version
//   pass          every reviewer's latest decision on it is pass
//   reject        some reviewer's latest decision on it is reject; waiting for a correction
//   regenerating  rejected, and a new draft has been asked for
// A correction or a regenerated draft is a new version, so the item is pending again.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "db/sqlite.h"

namespace covlm::db {

const char* review_schema_v4();

// A bad decision (unknown item, category or reviewer name, a reject without a category): the
// message says which; nothing was written.
struct ReviewError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct IssueCategory {
  int number = 0;     // 1..6, the keys in the review window
  std::string key;    // scene_overview, critical_objects, decision_reasoning, action, image_grounding, other
  std::string label;  // as the paper names it
};
std::vector<IssueCategory> issue_categories(Connection& c);
// "2", "critical_objects" or "Critical objects and V2X evidence" -> the key.
std::string category_key(Connection& c, const std::string& number_key_or_label);

void register_reviewer(Connection& c, const std::string& name);  // names: [A-Za-z0-9._-]{1,64}
std::vector<std::string> reviewers(Connection& c);

enum class Verdict { Pass, Reject };
const char* verdict_name(Verdict v);  // pass, reject

struct DecisionInput {
  std::string item_id;
  std::string reviewer;
  Verdict verdict = Verdict::Pass;
  std::vector<std::string> categories;  // numbers, keys or labels; at least one for a reject
  std::string note;
  std::string source = "mark";          // window, mark, import, merge
  std::optional<int> version_no;        // default: the item's current version
  bool audit = false;                   // the blind two-reviewer audit, kept apart
  std::string decided_at;               // default: now (UTC, ISO 8601)
};

struct Decision {
  int64_t decision_id = 0;
  std::string uid;  // stable across copies: SHA-256 of item, version, reviewer, verdict, time
  std::string item_id;
  int version_no = 0;
  std::string reviewer;
  int round = 0;    // the version's number: round 1 judges the first draft
  std::string verdict;
  std::vector<std::string> categories;  // keys
  std::string note, source, decided_at;
  bool audit = false;
};

// Validates and appends one decision in its own transaction (durable when this returns with a
// Full-durability connection). Throws ReviewError on bad input.
Decision record_decision(Connection& c, const DecisionInput& d);
// All or nothing: every decision is validated before any is written.
std::vector<Decision> record_decisions(Connection& c, const std::vector<DecisionInput>& ds);
std::vector<Decision> decisions(Connection& c, const std::string& item_id = "", bool audit = false);

struct ItemStatus {
  std::string item_id, layer, sample_id, template_id, split;
  int version_no = 0;       // current; 0 when the item has no version yet
  std::string origin;       // of the current version
  std::string draft_status; // passed / failed_checks (the automatic checks)
  std::string status;       // pending, pass, reject, regenerating (or undrafted)
  int decisions = 0;        // on the current version (main review)
};

struct StatusFilter {
  std::string layer, split, status, template_id, sample_id, reviewer_pending;  // "" = any
};
std::vector<ItemStatus> item_statuses(Connection& c, const StatusFilter& f = {});
std::optional<ItemStatus> item_status(Connection& c, const std::string& item_id);

// A reviewer's edit: a new version with origin "corrected", the checks left to the caller.
// Returns the new version number.
int add_correction(Connection& c, const std::string& item_id, const std::string& reviewer,
                   const std::string& content_json, const std::string& note);

struct RegenerationRequest {
  std::string item_id;
  int version_no = 0;  // the rejected version
  std::string reviewer, note, requested_at;
};
void request_regeneration(Connection& c, const std::string& item_id, const std::string& reviewer,
                          const std::string& note);
std::vector<RegenerationRequest> open_regeneration_requests(Connection& c);
void close_regeneration_request(Connection& c, const std::string& item_id, int new_version_no);

struct MergeReport {
  int64_t appended = 0, already_present = 0;
  std::vector<std::string> conflicts;  // same item version and reviewer, different verdicts
  int64_t corrections_appended = 0;
};
// Appends the decisions (and corrections) of another work database that this one lacks;
// never overwrites or deletes. Conflicting decisions are appended too (both stay on record)
// and reported.
MergeReport merge_decisions(Connection& into, const std::string& other_path);

}  // namespace covlm::db
