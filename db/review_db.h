// The human review (docs/review.md): registered reviewers, the paper's six issue categories,
// append-only decisions on item versions, corrections and regeneration requests, the derived
// status of every item, and merging a reviewer's copy back (work-database schema v4, v5).
//
// Every decision is bound to the text it judged: it stores the version number and the SHA-256
// of that version's exact stored content, and a decision whose hash is not its version's is
// refused on every path (mark, window, import, merge). A version whose automatic checks fail
// can only be passed with an override note, which is stored with the decision.
//
// Status of an item, from its current version (highest version number) and the decisions on its
// text (a decision on an earlier version with the same text counts; "latest" is by decided_at,
// then uid, so the order decisions arrived in never matters):
//   undrafted     no version yet
//   pending       no decision on the current version, or only passes of a version that fails
//                 its checks without an override
//   pass          every reviewer's latest decision on it is pass (with an override when the
//                 version fails a check)
//   reject        some reviewer's latest decision on it is reject; waiting for a correction
//   regenerating  rejected, and a new draft has been asked for
//   conflict      a merge found two reviewers' corrections of the same version, or one
//                 reviewer's two verdicts on it; a new decision on the current version resolves it
// A correction or a regenerated draft is a new version, so the item is pending again.
//
// Transactions: every function that writes opens its own (BEGIN IMMEDIATE) unless it says so.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "builder/rules.h"
#include "db/sqlite.h"

namespace covlm::db {

const char* review_schema_v4();
// Schema v8: every stored decision's uid recomputed from its content (decision_uid), the
// retractions following their decisions' new uids.
void migrate_review_v9(Connection& c);
// Schema v5: content hash and override note per decision (existing decisions get the hash of
// the version they name), merge conflicts, and the audit tables (db/audit_db.h).
void migrate_review_v5(Connection& c);

// A bad decision (unknown item, category or reviewer name, a reject without a category, a hash
// that is not the version's, a failing version passed without an override): the message says
// which, one line per bad input; nothing was written.
struct ReviewError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

enum class ReviewStatus { Undrafted, Pending, Pass, Reject, Regenerating, Conflict };
const char* review_status_name(ReviewStatus s);
std::optional<ReviewStatus> parse_review_status(std::string_view name);
// Throws ReviewError naming the accepted names.
ReviewStatus require_review_status(std::string_view name);
std::string review_status_names();  // "undrafted, pending, pass, reject, regenerating, conflict"

// The paper's issue categories: the one table (the schema's rows, the window's keys, the CLI's
// help and the error messages are made from it).
struct IssueCategoryDef {
  int number;         // the key in the review window
  const char* key;    // as stored in decisions
  const char* label;  // as the paper names it
};
inline constexpr std::array<IssueCategoryDef, 6> kIssueCategories = {{
    {1, "scene_overview", "Scene overview"},
    {2, "critical_objects", "Critical objects and V2X evidence"},
    {3, "decision_reasoning", "Decision reasoning"},
    {4, "action", "Action"},
    {5, "image_grounding", "Image grounding"},
    {6, "other", "Other"},
}};
// "1-6 or scene_overview, critical_objects, ..." for help texts and errors.
std::string issue_category_help();
// "1-6": the window's digit keys.
std::string issue_category_numbers();

struct IssueCategory {
  int number = 0;
  std::string key;
  std::string label;
};
std::vector<IssueCategory> issue_categories(Connection& c);
// "2", "critical_objects" or "Critical objects and V2X evidence" -> the key.
std::string category_key(Connection& c, const std::string& number_key_or_label);

// Reviewer names: [A-Za-z0-9._-]{1,64}, compared case-sensitively. Registering a name that is
// a case variant of a registered one or within edit distance 2 of one is refused unless
// allow_similar (the CLI's --new-reviewer): "alcie" is far more often a typo than a person.
void register_reviewer(Connection& c, const std::string& name, bool allow_similar = false);
std::vector<std::string> reviewers(Connection& c);
// Throws ReviewError unless the name is registered, listing the registered names and the
// closest one.
void require_reviewer(Connection& c, const std::string& name);
bool valid_reviewer_name(const std::string& name);

enum class Verdict { Pass, Reject };
const char* verdict_name(Verdict v);  // pass, reject

// SHA-256 (hex) of a version's stored content: what a decision's content_sha256 must equal.
std::string content_sha256(const std::string& content_json);

struct DecisionInput {
  std::string item_id;
  std::string reviewer;
  Verdict verdict = Verdict::Pass;
  std::vector<std::string> categories;  // numbers, keys or labels; at least one for a reject
  std::string note;
  std::string source = "mark";          // window, mark, import, merge
  std::optional<int> version_no;        // default: the item's current version (audit: 1)
  // The hash of the text the reviewer saw (an import or merge carries it); refused unless it is
  // the version's. Default: the version's own.
  std::optional<std::string> content_sha256;
  // Why a version that fails its checks passes anyway; required for such a pass.
  std::string override_checks;
  bool audit = false;                   // the blind two-reviewer audit, kept apart
  std::string decided_at;               // default: now (UTC, ISO 8601)
  std::string uid;                      // default: derived; a uid already stored is skipped
  // When the reviewer took this decision back (an exported decision carries its undo): the
  // retraction is recorded with it, or for it when the decision is already stored. Not for
  // the audit, whose decisions are never retracted.
  std::string retracted_at;
  bool new_reviewer = false;            // register the reviewer if unknown (even a near-duplicate)
  std::string where;                    // "file:line" for the error message
};

struct Decision {
  int64_t decision_id = 0;
  std::string uid;  // decision_uid(): the same decision has the same uid in every copy
  std::string item_id;
  int version_no = 0;
  std::string reviewer;
  int round = 0;    // the version's number: round 1 judges the first draft
  std::string verdict;
  std::vector<std::string> categories;  // keys
  std::string note, source, decided_at;
  bool audit = false;
  std::string content_sha256;   // of the version judged
  std::string override_checks;  // non-empty: passed although a check fails
  std::string retracted_at;     // "" unless taken back (review_retractions.h)
};

// A decision's identity: SHA-256 of its item, the hash of the text judged, reviewer, verdict,
// categories, note, decided_at and audit flag. An imported or merged decision whose uid is not
// this is refused, so a uid can neither be borrowed nor forged.
std::string decision_uid(const Decision& d);

// How far ahead of this machine's clock a decided_at or retracted_at may be.
inline constexpr int kClockSkewSeconds = 300;

// The field limits of the rules the database was built with (templates_dir()/<rules_version>.json
// when the meta table names one that exists, else the default rules file).
FieldLimits field_limits(Connection& c);

// Validates and appends one decision in its own transaction (durable when this returns with a
// Full-durability connection). Throws ReviewError on bad input.
Decision record_decision(Connection& c, const DecisionInput& d);
// All or nothing: every decision is validated before any is written, and every bad one is
// named in the error. Inputs whose uid is already stored are skipped (counted in
// already_present when given).
// Inputs with retracted_at add their retraction, once (counted in retracted when given).
std::vector<Decision> record_decisions(Connection& c, const std::vector<DecisionInput>& ds,
                                       int64_t* already_present = nullptr, int64_t* retracted = nullptr);
// The error lines record_decisions would give (empty: every input is valid); writes nothing.
std::vector<std::string> decision_errors(Connection& c, const std::vector<DecisionInput>& ds);
std::vector<Decision> decisions(Connection& c, const std::string& item_id = "", bool audit = false);

struct ItemStatus {
  std::string item_id, layer, sample_id, template_id, split;
  int version_no = 0;       // current; 0 when the item has no version yet
  std::string origin;       // of the current version
  std::string draft_status; // passed / failed_checks / unchecked (the automatic checks)
  std::string status;       // review_status_name(code)
  int decisions = 0;        // reviewers with a decision on the current version (main review)
  ReviewStatus code = ReviewStatus::Undrafted;
  int overrides = 0;        // of those, passes that override failing checks
};

struct StatusFilter {
  std::string layer, split, status, template_id, sample_id, reviewer_pending;  // "" = any
};
// Throws ReviewError for an unknown status name in the filter.
std::vector<ItemStatus> item_statuses(Connection& c, const StatusFilter& f = {});
std::optional<ItemStatus> item_status(Connection& c, const std::string& item_id);

// `review status`: every section over the filtered items, each reviewer counted once per item
// (their latest decision on its current version).
struct ReviewSummary {
  int64_t items = 0;
  std::map<std::string, std::map<std::string, int64_t>> by_layer_and_status;
  std::map<std::string, std::map<std::string, int64_t>> by_reviewer;  // reviewer -> verdict -> items
  std::map<std::string, int64_t> reject_categories;                   // key -> items
  int64_t overrides = 0;           // passes of failing versions with an override
  std::vector<std::string> conflicts;  // unresolved merge conflicts of the filtered items
  std::vector<ItemStatus> statuses;
};
ReviewSummary review_summary(Connection& c, const StatusFilter& f = {});

// A reviewer's edit: a new version with origin "corrected" and draft_status "unchecked" (the
// caller runs the checks and stores them with replace_checks). Returns the new version number.
int add_correction(Connection& c, const std::string& item_id, const std::string& reviewer,
                   const std::string& content_json, const std::string& note);

struct RegenerationRequest {
  std::string item_id;
  int version_no = 0;  // the rejected version
  std::string reviewer, note, requested_at;
};
void request_regeneration(Connection& c, const std::string& item_id, const std::string& reviewer,
                          const std::string& note);
// Queues the given items (default: every rejected item) that have no open request, each with
// `note` or else the latest reject note on it, naming the registered reviewer who asked.
// Explicit items must be rejected unless any_status (ReviewError naming the others). Returns the
// items queued.
std::vector<std::string> request_regenerations(Connection& c, std::vector<std::string> items,
                                               const std::string& reviewer, const std::string& note,
                                               bool any_status = false);
std::vector<RegenerationRequest> open_regeneration_requests(Connection& c);
void close_regeneration_request(Connection& c, const std::string& item_id, int new_version_no);

struct MergeReport {
  int64_t appended = 0, already_present = 0;
  int64_t corrections_appended = 0;  // versions of the copy this database lacked
  int64_t renumbered = 0;            // of them, stored under a new number (the number was taken)
  std::vector<std::string> refused;  // decisions not taken: hash not their version's, unknown item
  // The versions brought in, stored unchecked: the caller runs the checks on each (the copy's
  // statuses and check results are never taken).
  std::vector<std::pair<std::string, int>> to_check;
  std::vector<std::string> conflicts;  // every unresolved conflict after the merge
};
// Appends the versions and decisions of another work database that this one lacks; never
// overwrites or deletes. Refused (ReviewError, nothing written) when the copy was built with other
// rules or from other source data. A copy's decision is refused when its uid is not its content's,
// its reviewer is not registered here and is close to a registered name, or it is an audit
// decision on an item in no sample here or a second audit verdict of its auditor; its
// retractions obey the rules of db/review_retractions.h. A copy's correction whose number is taken here by other text becomes
// a new version; decisions follow the text they judged (by hash). Conflicts are stored and
// reported by every merge until a new decision on the version resolves them; merging the same
// copy again changes nothing.
MergeReport merge_decisions(Connection& into, const std::string& other_path);
// Unresolved conflicts, "" = every item.
std::vector<std::string> unresolved_conflicts(Connection& c, const std::string& item_id = "");

// A consistent copy (VACUUM INTO) for a reviewer who works offline; `out` must not exist.
void checkout_copy(Connection& c, const std::string& out);

}  // namespace covlm::db
