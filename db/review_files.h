// Decisions as files: reading a JSONL or CSV decision file for `review import`, and writing the
// decisions as JSONL or CSV (`review export-decisions`) in the form the reader takes back.
//
// Fields (JSONL keys, CSV header names; only item_id and verdict are required):
//   item_id, reviewer, verdict (pass | reject), categories (a list, or "2;3" in one field), note,
//   decided_at (RFC 3339 UTC), version (default: the current version; the audit: 1),
//   content_sha256 (the text judged; must be that version's), override_checks, uid (must be the
//   decision's own, db::decision_uid; a decision already stored is skipped), retracted_at (the
//   reviewer took the decision back: the retraction comes with it, also onto the decision already
//   stored), audit (true: an audit decision; without it, the --audit flag decides). round and
//   source are written, ignored on reading. Any other field, a field given twice (a CSV column or
//   a JSON key), a malformed CSV quote, invalid UTF-8 or an empty file is an error naming the
//   file and line. A UTF-8 byte-order mark is skipped.
#pragma once

#include <string>
#include <vector>

#include "db/review_db.h"

namespace covlm::db {

struct DecisionFile {
  std::vector<DecisionInput> decisions;  // each with where = "file:line"
  std::vector<std::string> errors;       // "file:line: ..." for rows that could not be read
};

// Rows without a reviewer get `default_reviewer`. A row without a time is the decision already
// stored with the same content when there is one (db/review_db.h), so importing the same rows
// again, in any order or beside new ones, adds nothing.
DecisionFile read_decision_file(const std::string& path, const std::string& default_reviewer, bool audit);

struct ImportReport {
  int64_t imported = 0, already_present = 0, retracted = 0;  // retracted: retractions added
};
// Reads and records the file all or nothing; throws ReviewError listing every bad row
// (file:line), both unreadable rows and refused decisions.
ImportReport import_decision_file(Connection& c, const std::string& path, const std::string& default_reviewer,
                                  bool audit, bool new_reviewers);

// "jsonl" or "csv", oldest first, each with its retraction's time when it has one and its audit
// flag. A CSV cell that starts like a formula (=, +, -, @, tab, CR) is written with a leading
// apostrophe, which the reader takes off.
std::string decisions_text(const std::vector<Decision>& ds, const std::string& format);

}  // namespace covlm::db
