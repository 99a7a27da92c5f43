// A reviewer's correction, from the window (E) or `covlm review correct`: stored as a new version
// first (a check that cannot run must not cost the edit), then every check runs on it and the
// results are stored with it. A correction that fails a check is kept, marked failed_checks, and
// can only be passed with an override (db/review_db.h).
#pragma once

#include <string>
#include <vector>

#include "builder/frame/frame_context.h"
#include "db/drafts_db.h"
#include "db/work_db.h"

namespace covlm::review {

struct CorrectionResult {
  int version_no = 0;
  bool checked = false;  // the checks ran (else draft_status stays "unchecked")
  bool passed = false;
  std::vector<db::CheckRecord> checks;
  std::string error;     // why the checks could not run
};

// Every check on `content_json` as the item's correction, without storing anything: the window's
// editor runs this as the reviewer types. `version_no` stays 0.
CorrectionResult run_checks(db::WorkDb& db, const std::string& item_id, const std::string& content_json,
                            const FrameContext* context = nullptr);

// Why `content_json` cannot be saved as the item's correction (empty: it can): not a JSON object,
// a key given twice, a string over the rules' limit, or a rule-owned field (question, options,
// template_id, answer_source, rule_answer, the ids; the answer of a rule-computed L3 item)
// different from the current version's. Each line names the field.
std::vector<std::string> correction_problems(db::WorkDb& db, const std::string& item_id, const std::string& content_json);

// Runs every check on a stored version and stores the results with it (a merge brings versions
// in unchecked). r.error says why the checks could not run; the version then stays unchecked.
CorrectionResult recheck_version(db::WorkDb& db, const std::string& item_id, int version_no);

// `context` is the item's frame, when the caller has it loaded; null loads it. Throws
// db::ReviewError for bad input, naming each problem of correction_problems (nothing stored).
CorrectionResult save_correction(db::WorkDb& db, const std::string& item_id, const std::string& reviewer,
                                 const std::string& content_json, const std::string& note,
                                 const FrameContext* context = nullptr);

}  // namespace covlm::review
