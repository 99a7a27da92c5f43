#include "db/review_retractions.h"

namespace covlm::db {

void migrate_review_v7(Connection& c) {
  c.exec(R"sql(
CREATE TABLE IF NOT EXISTS decision_retractions(
  retraction_id INTEGER PRIMARY KEY,
  decision_uid TEXT NOT NULL UNIQUE REFERENCES decisions(uid),
  item_id TEXT NOT NULL REFERENCES items(item_id) ON DELETE CASCADE,
  reviewer TEXT NOT NULL REFERENCES reviewers(name),
  retracted_at TEXT NOT NULL,
  source TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS decision_retractions_by_item ON decision_retractions(item_id);
)sql");
}

Retraction retract_decision(Connection& c, const std::string& uid, const std::string& reviewer,
                            const std::string& source) {
  Transaction tx(c);
  Statement s(c, "SELECT item_id, reviewer, audit FROM decisions WHERE uid = ?");
  s.bind(1, uid);
  if (!s.step()) throw ReviewError("no decision with uid " + uid);
  Retraction r;
  r.decision_uid = uid;
  r.item_id = s.text(0);
  if (s.text(1) != reviewer)
    throw ReviewError("the decision on '" + r.item_id + "' is " + s.text(1) + "'s; only they can retract it");
  if (s.integer(2) != 0) throw ReviewError("audit decisions on '" + r.item_id + "' cannot be retracted");
  {
    Statement q(c, "SELECT 1 FROM decision_retractions WHERE decision_uid = ?");
    q.bind(1, uid);
    if (q.step()) throw ReviewError("the decision on '" + r.item_id + "' is already retracted");
  }
  r.reviewer = reviewer;
  r.retracted_at = now_utc(c);
  r.source = source;
  append_retraction(c, r);
  tx.commit();
  return r;
}

bool append_retraction(Connection& c, const Retraction& r) {
  // Whoever brings the retraction (the window, an import, a merge), it must be the decision's own
  // reviewer undoing it on its own item, later than it was taken, and never an audit verdict.
  Statement s(c, "SELECT item_id, reviewer, audit, decided_at FROM main.decisions WHERE uid = ?");
  s.bind(1, r.decision_uid);
  if (!s.step()) throw ReviewError("a retraction names decision " + r.decision_uid + ", which is not stored");
  const std::string what = "the retraction of decision " + r.decision_uid.substr(0, 12) + " (" + s.text(1) + " on '" +
                           s.text(0) + "')";
  if (s.integer(2) != 0) throw ReviewError(what + ": audit decisions are never retracted");
  if (s.text(1) != r.reviewer) throw ReviewError(what + ": only " + s.text(1) + " may retract it, not " + r.reviewer);
  if (s.text(0) != r.item_id) throw ReviewError(what + ": it names item '" + r.item_id + "' instead");
  if (r.retracted_at < s.text(3))
    throw ReviewError(what + ": retracted at " + r.retracted_at + ", before it was decided (" + s.text(3) + ")");
  Statement ins(c, "INSERT OR IGNORE INTO main.decision_retractions(decision_uid, item_id, reviewer, retracted_at, source) "
                   "VALUES(?, ?, ?, ?, ?)");
  ins.bind(1, r.decision_uid).bind(2, r.item_id).bind(3, r.reviewer).bind(4, r.retracted_at).bind(5, r.source).run();
  return c.changes() > 0;
}

std::vector<Retraction> retractions(Connection& c, const std::string& item_id) {
  Statement s(c, "SELECT decision_uid, item_id, reviewer, retracted_at, source FROM decision_retractions "
                 "WHERE ?1 = '' OR item_id = ?1 ORDER BY retraction_id");
  s.bind(1, item_id);
  std::vector<Retraction> out;
  while (s.step()) out.push_back({s.text(0), s.text(1), s.text(2), s.text(3), s.text(4)});
  return out;
}

}  // namespace covlm::db
