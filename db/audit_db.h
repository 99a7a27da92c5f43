// The two-reviewer audit's records: frozen samples with their strata, allocation and
// rank keys, each auditor's verdict on the sampled items' first-pass versions, and the
// adjudicated label of every disagreement. The audit decisions themselves are ordinary
// decisions with audit = 1 (db/review_db.h); nothing here changes or hides them.
//
// Tables (part of the work-database schema since v5):
//   audit_samples(sample_id, seed, n, layers, strata_spec, pool_size, pool_digest, created_at)
//   audit_strata(sample_id, stratum, size, allocated)
//   audit_items(sample_id, item_id, stratum, rank_hex, position)
//   audit_adjudications(sample_id, item_id, verdict, categories, note, adjudicator, decided_at)
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "db/review_db.h"
#include "db/sqlite.h"

namespace covlm::db {

// Bad audit input (no such sample, an item outside it, adjudicating an agreement, not exactly
// two auditors): the message says which; nothing was written.
struct AuditError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The tables' SQL (IF NOT EXISTS: databases that got them before v5 keep theirs).
const char* audit_schema();

// The columns a stratum can be defined from.
//   layer     L2, L3, L4
//   group     the CDQA template group for L3 (prediction, maneuver_qa, v2x_evidence),
//             "scene" for L2, "rationale" for L4
//   split     the frame's split (train, val)
//   template  the L3 template id; "scene" / "rationale" as for group on L2 / L4
inline const std::vector<std::string> kAuditStrataColumns = {"layer", "group", "split", "template"};

struct AuditSampleOptions {
  std::int64_t n = 100;
  std::uint64_t seed = 0;
  std::vector<std::string> strata = {"layer", "group"};  // empty: one stratum for the pool
  std::vector<std::string> layers = {"L3", "L4"};
  std::filesystem::path templates_dir;  // for the L3 groups; empty: templates_dir()
};

struct AuditStratum {
  std::string stratum;  // column values joined by '|', in the order of strata_spec
  std::int64_t size = 0;       // N_h in the pool
  std::int64_t allocated = 0;  // k_h in the sample
};

struct AuditItem {
  std::string item_id, stratum, rank_hex;
  std::int64_t position = 0;  // 0-based, by (stratum, rank key, item id)
};

struct AuditSample {
  std::int64_t sample_id = 0;
  std::uint64_t seed = 0;
  std::int64_t n = 0;                    // as asked; items.size() is smaller when the pool is
  std::vector<std::string> layers;       // sorted
  std::vector<std::string> strata_spec;  // as given
  std::int64_t pool_size = 0;            // N
  std::string pool_digest;               // SHA-256 of the sorted pool ids (audit_sample.h)
  std::string created_at;
  std::vector<AuditStratum> strata;  // ascending by stratum
  std::vector<AuditItem> items;      // by position
  bool already_drawn = false;        // draw_audit_sample found this sample stored
};

// Freezes the pool (the items of the layers that have a version 1), allocates n over the strata
// by largest remainder, selects by hash rank, and stores it all. The same seed, n, layers,
// strata and pool return the sample already stored (already_drawn) instead of a copy; any other
// seed or a changed pool makes a new sample. Throws AuditError on an unknown layer or strata
// column, n < 1, an empty pool, or an L3 template missing from the catalog.
AuditSample draw_audit_sample(Connection& c, const AuditSampleOptions& options);

std::optional<AuditSample> audit_sample(Connection& c, std::int64_t sample_id);
std::optional<AuditSample> latest_audit_sample(Connection& c);  // highest sample id
std::optional<AuditSample> first_audit_sample(Connection& c);   // lowest sample id
// Every sample without its items, ascending by id (for listings).
std::vector<AuditSample> audit_samples(Connection& c);
// The sample, or the first one drawn when sample_id is 0 (a new draw never changes what a
// command without --sample uses); throws AuditError when there is none.
AuditSample require_audit_sample(Connection& c, std::int64_t sample_id = 0);

// In any stored sample (the gate for `review mark --audit`).
bool is_in_audit_sample(Connection& c, const std::string& item_id);
// In this sample.
bool is_in_audit_sample(Connection& c, std::int64_t sample_id, const std::string& item_id);

// The samples whose audit is open: some item has fewer than two auditors' verdicts. While one is,
// the audit decisions are not read out (`review export-decisions --audit` refuses without
// --force): an auditor who read the other's verdicts would not judge blind. One line per open
// sample ("sample 1: 12 of 40 items have both verdicts").
std::vector<std::string> open_audit_samples(Connection& c);
// Records that the audit decisions were read while a sample was open (meta audit_forced_reads,
// a JSON list of {command, at}), inside its own transaction.
void record_forced_audit_read(Connection& c, const std::string& command);

// One auditor's standing verdict on a sampled item: their latest audit decision on version 1
// (the text as first drafted). Decisions on later versions are not part of the audit.
struct AuditJudgement {
  std::string reviewer;
  std::string verdict;                  // pass, reject
  std::vector<std::string> categories;  // keys
  std::string note, decided_at;
  std::int64_t decision_id = 0;
};

struct AuditJudgements {
  // item -> reviewer -> judgement, for the sample's items only.
  std::map<std::string, std::map<std::string, AuditJudgement>> by_item;
  std::vector<std::string> reviewers;      // with at least one judgement here, sorted
  std::int64_t other_version_decisions = 0;  // audit decisions on the items' later versions (ignored)
};
AuditJudgements audit_judgements(Connection& c, const AuditSample& sample);

// The two auditors: `given` when it names exactly two distinct reviewers, else (given empty)
// the reviewers with judgements on the sample. Throws AuditError unless that makes two.
std::vector<std::string> audit_reviewer_pair(const AuditJudgements& j, const std::vector<std::string>& given = {});

struct Adjudication {
  std::int64_t adjudication_id = 0;
  std::int64_t sample_id = 0;
  std::string item_id, verdict;         // pass, reject
  std::vector<std::string> categories;  // keys
  std::string note, adjudicator, decided_at;
};

struct AdjudicationInput {
  std::int64_t sample_id = 0;  // 0: the first sample
  std::string item_id;
  Verdict verdict = Verdict::Pass;
  std::vector<std::string> categories;  // numbers, keys or labels; at least one for a reject
  std::string note;
  std::string adjudicator;
  std::vector<std::string> reviewers;   // the two auditors; empty: those with judgements on the sample
  std::string decided_at;               // default: now (UTC, ISO 8601)
};

// Records the final label of an item on which the two auditors' verdicts differ. Appends (a
// later adjudication of the same item supersedes an earlier one); the auditors' decisions stay
// as they were. Throws AuditError when the item is not in the sample, one auditor has not
// judged it, both gave the same verdict, or the adjudicator judged the item in the audit;
// ReviewError on a bad category or an unregistered name.
Adjudication adjudicate(Connection& c, const AdjudicationInput& in);
Adjudication adjudicate(Connection& c, std::int64_t sample_id, const std::string& item_id, Verdict verdict,
                        const std::vector<std::string>& categories, const std::string& note,
                        const std::string& adjudicator);

// The standing adjudication per item of the sample (the latest for each).
std::map<std::string, Adjudication> adjudications(Connection& c, std::int64_t sample_id);

}  // namespace covlm::db
