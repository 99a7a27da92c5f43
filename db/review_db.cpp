#include "db/review_db.h"

#include <algorithm>
#include <cctype>
#include <set>

#include <nlohmann/json.hpp>

#include "builder/util/sha256.h"

namespace covlm::db {
namespace {

using json = nlohmann::json;

std::string now_utc(Connection& c) {
  Statement s(c, "SELECT strftime('%Y-%m-%dT%H:%M:%fZ', 'now')");
  s.step();
  return s.text(0);
}

std::string lower(std::string s) {
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return s;
}

std::optional<int> current_version_no(Connection& c, const std::string& item_id) {
  Statement s(c, "SELECT MAX(version_no) FROM item_versions WHERE item_id = ?");
  s.bind(1, item_id);
  if (!s.step() || s.is_null(0)) return std::nullopt;
  return s.integer(0);
}

bool item_exists(Connection& c, const std::string& item_id) {
  Statement s(c, "SELECT 1 FROM items WHERE item_id = ?");
  s.bind(1, item_id);
  return s.step();
}

bool valid_name(const std::string& n) {
  return !n.empty() && n.size() <= 64 && std::all_of(n.begin(), n.end(), [](char ch) {
    return std::isalnum(static_cast<unsigned char>(ch)) || ch == '.' || ch == '_' || ch == '-';
  });
}

Decision read_decision(const Statement& s) {
  Decision d;
  d.decision_id = s.int64(0);
  d.uid = s.text(1);
  d.item_id = s.text(2);
  d.version_no = s.integer(3);
  d.reviewer = s.text(4);
  d.round = s.integer(5);
  d.verdict = s.text(6);
  d.categories = json::parse(s.text(7)).get<std::vector<std::string>>();
  d.note = s.text(8);
  d.source = s.text(9);
  d.decided_at = s.text(10);
  d.audit = s.integer(11) != 0;
  return d;
}

constexpr const char* kDecisionColumns =
    "decision_id, uid, item_id, version_no, reviewer, round, verdict, categories, note, source, decided_at, audit";

// Checks one decision and resolves its defaults; writes nothing.
Decision validate(Connection& c, const DecisionInput& in, const std::map<std::string, std::string>& cats) {
  if (!item_exists(c, in.item_id)) throw ReviewError("unknown item '" + in.item_id + "'");
  if (!valid_name(in.reviewer))
    throw ReviewError("reviewer name '" + in.reviewer + "': expected 1-64 letters, digits, '.', '_' or '-'");
  const auto cur = current_version_no(c, in.item_id);
  if (!cur) throw ReviewError("item '" + in.item_id + "' has no drafted version to review yet");
  Decision d;
  d.item_id = in.item_id;
  d.version_no = in.version_no.value_or(*cur);
  if (d.version_no < 1 || d.version_no > *cur)
    throw ReviewError("item '" + in.item_id + "' has no version " + std::to_string(d.version_no) +
                      " (versions 1-" + std::to_string(*cur) + ")");
  d.reviewer = in.reviewer;
  d.round = d.version_no;
  d.verdict = verdict_name(in.verdict);
  std::set<std::string> seen;
  for (const auto& raw : in.categories) {
    auto it = cats.find(lower(raw));
    if (it == cats.end())
      throw ReviewError("unknown issue category '" + raw +
                        "' (expected 1-6 or scene_overview, critical_objects, decision_reasoning, action, "
                        "image_grounding, other)");
    if (seen.insert(it->second).second) d.categories.push_back(it->second);
  }
  if (in.verdict == Verdict::Reject && d.categories.empty())
    throw ReviewError("a reject of '" + in.item_id + "' needs at least one issue category");
  if (in.verdict == Verdict::Pass && !d.categories.empty())
    throw ReviewError("a pass of '" + in.item_id + "' cannot carry issue categories");
  d.note = in.note;
  d.source = in.source;
  d.audit = in.audit;
  d.decided_at = in.decided_at.empty() ? now_utc(c) : in.decided_at;
  d.uid = sha256_hex(json::array({d.item_id, d.version_no, d.reviewer, d.verdict, d.categories, d.note,
                                  d.decided_at, d.audit})
                         .dump());
  return d;
}

std::map<std::string, std::string> category_lookup(Connection& c) {
  std::map<std::string, std::string> m;
  for (const auto& k : issue_categories(c)) {
    m[std::to_string(k.number)] = k.key;
    m[k.key] = k.key;
    m[lower(k.label)] = k.key;
  }
  return m;
}

void insert_decision(Connection& c, Decision& d) {
  Statement r(c, "INSERT OR IGNORE INTO reviewers(name) VALUES(?)");
  r.bind(1, d.reviewer).run();
  Statement s(c,
              "INSERT INTO decisions(uid, item_id, version_no, reviewer, round, verdict, categories, note, source, "
              "decided_at, audit) VALUES(?,?,?,?,?,?,?,?,?,?,?)");
  s.bind(1, d.uid).bind(2, d.item_id).bind(3, d.version_no).bind(4, d.reviewer).bind(5, d.round);
  s.bind(6, d.verdict).bind(7, json(d.categories).dump()).bind(8, d.note).bind(9, d.source).bind(10, d.decided_at);
  s.bind(11, d.audit ? 1 : 0).run();
  d.decision_id = c.last_insert_rowid();
}

}  // namespace

const char* review_schema_v4() {
  return R"sql(
CREATE TABLE IF NOT EXISTS reviewers(
  name TEXT PRIMARY KEY,
  registered_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')));
CREATE TABLE IF NOT EXISTS issue_categories(
  number INTEGER PRIMARY KEY,
  key TEXT NOT NULL UNIQUE,
  label TEXT NOT NULL);
INSERT OR IGNORE INTO issue_categories(number, key, label) VALUES
  (1, 'scene_overview', 'Scene overview'),
  (2, 'critical_objects', 'Critical objects and V2X evidence'),
  (3, 'decision_reasoning', 'Decision reasoning'),
  (4, 'action', 'Action'),
  (5, 'image_grounding', 'Image grounding'),
  (6, 'other', 'Other');
CREATE TABLE IF NOT EXISTS decisions(
  decision_id INTEGER PRIMARY KEY,
  uid TEXT NOT NULL UNIQUE,
  item_id TEXT NOT NULL REFERENCES items(item_id) ON DELETE CASCADE,
  version_no INTEGER NOT NULL,
  reviewer TEXT NOT NULL REFERENCES reviewers(name),
  round INTEGER NOT NULL,
  verdict TEXT NOT NULL CHECK(verdict IN ('pass', 'reject')),
  categories TEXT NOT NULL,
  note TEXT NOT NULL,
  source TEXT NOT NULL,
  decided_at TEXT NOT NULL,
  audit INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS decisions_by_item ON decisions(item_id, audit, version_no, reviewer, decision_id);
CREATE TABLE IF NOT EXISTS regeneration_requests(
  item_id TEXT NOT NULL REFERENCES items(item_id) ON DELETE CASCADE,
  version_no INTEGER NOT NULL,
  reviewer TEXT NOT NULL,
  note TEXT NOT NULL,
  requested_at TEXT NOT NULL,
  new_version_no INTEGER,
  PRIMARY KEY(item_id, version_no));
)sql";
}

const char* verdict_name(Verdict v) { return v == Verdict::Pass ? "pass" : "reject"; }

std::vector<IssueCategory> issue_categories(Connection& c) {
  Statement s(c, "SELECT number, key, label FROM issue_categories ORDER BY number");
  std::vector<IssueCategory> out;
  while (s.step()) out.push_back({s.integer(0), s.text(1), s.text(2)});
  return out;
}

std::string category_key(Connection& c, const std::string& v) {
  const auto m = category_lookup(c);
  auto it = m.find(lower(v));
  if (it == m.end()) throw ReviewError("unknown issue category '" + v + "'");
  return it->second;
}

void register_reviewer(Connection& c, const std::string& name) {
  if (!valid_name(name)) throw ReviewError("reviewer name '" + name + "': expected 1-64 letters, digits, '.', '_' or '-'");
  Statement s(c, "INSERT OR IGNORE INTO reviewers(name) VALUES(?)");
  s.bind(1, name).run();
}

std::vector<std::string> reviewers(Connection& c) {
  Statement s(c, "SELECT name FROM reviewers ORDER BY name");
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.text(0));
  return out;
}

Decision record_decision(Connection& c, const DecisionInput& in) { return record_decisions(c, {in}).at(0); }

std::vector<Decision> record_decisions(Connection& c, const std::vector<DecisionInput>& ds) {
  const auto cats = category_lookup(c);
  Transaction tx(c);
  std::vector<Decision> out;
  out.reserve(ds.size());
  for (const auto& in : ds) out.push_back(validate(c, in, cats));
  for (auto& d : out) insert_decision(c, d);
  tx.commit();
  return out;
}

std::vector<Decision> decisions(Connection& c, const std::string& item_id, bool audit) {
  Statement s(c, std::string("SELECT ") + kDecisionColumns +
                     " FROM decisions WHERE (?1 = '' OR item_id = ?1) AND audit = ?2 ORDER BY decision_id");
  s.bind(1, item_id).bind(2, audit ? 1 : 0);
  std::vector<Decision> out;
  while (s.step()) out.push_back(read_decision(s));
  return out;
}

std::vector<ItemStatus> item_statuses(Connection& c, const StatusFilter& f) {
  std::vector<ItemStatus> out;
  std::map<std::string, size_t> index;
  {
    Statement s(c,
                "SELECT i.item_id, i.layer, i.sample_id, i.template_id, fr.split, "
                "COALESCE(v.version_no, 0), COALESCE(v.origin, ''), COALESCE(v.draft_status, '') "
                "FROM items i JOIN frames fr ON fr.sample_id = i.sample_id "
                "LEFT JOIN item_versions v ON v.item_id = i.item_id AND v.version_no = "
                "(SELECT MAX(version_no) FROM item_versions w WHERE w.item_id = i.item_id) "
                "WHERE (?1 = '' OR i.layer = ?1) AND (?2 = '' OR fr.split = ?2) AND (?3 = '' OR i.template_id = ?3) "
                "AND (?4 = '' OR i.sample_id = ?4) ORDER BY i.sample_id, i.layer, i.position");
    s.bind(1, f.layer).bind(2, f.split).bind(3, f.template_id).bind(4, f.sample_id);
    while (s.step()) {
      ItemStatus st{s.text(0), s.text(1), s.text(2), s.text(3), s.text(4), s.integer(5), s.text(6), s.text(7),
                    s.integer(5) ? "pending" : "undrafted", 0};
      index[st.item_id] = out.size();
      out.push_back(std::move(st));
    }
  }
  // Each reviewer's latest main-review verdict on the current version.
  std::map<std::string, std::map<std::string, std::string>> latest;  // item -> reviewer -> verdict
  {
    // One frame's status (the window, a sheet) must not read every decision of the database.
    Statement s(c, "SELECT d.item_id, d.version_no, d.reviewer, d.verdict FROM decisions d "
                   "WHERE d.audit = 0 AND (?1 = '' OR d.item_id IN (SELECT item_id FROM items WHERE sample_id = ?1)) "
                   "ORDER BY d.decision_id");
    s.bind(1, f.sample_id);
    while (s.step()) {
      auto it = index.find(s.text(0));
      if (it == index.end() || out[it->second].version_no != s.integer(1)) continue;
      latest[s.text(0)][s.text(2)] = s.text(3);
    }
  }
  std::set<std::string> regenerating;
  for (const auto& r : open_regeneration_requests(c)) regenerating.insert(r.item_id + "#" + std::to_string(r.version_no));
  for (auto& st : out) {
    auto it = latest.find(st.item_id);
    if (it == latest.end()) continue;
    st.decisions = static_cast<int>(it->second.size());
    const bool rejected = std::any_of(it->second.begin(), it->second.end(), [](const auto& kv) { return kv.second == "reject"; });
    st.status = !rejected ? "pass"
                : regenerating.count(st.item_id + "#" + std::to_string(st.version_no)) ? "regenerating"
                                                                                       : "reject";
  }
  std::vector<ItemStatus> kept;
  for (auto& st : out) {
    if (!f.status.empty() && st.status != f.status) continue;
    if (!f.reviewer_pending.empty()) {
      auto it = latest.find(st.item_id);
      if (st.version_no == 0 || (it != latest.end() && it->second.count(f.reviewer_pending))) continue;
    }
    kept.push_back(std::move(st));
  }
  return kept;
}

std::optional<ItemStatus> item_status(Connection& c, const std::string& item_id) {
  StatusFilter f;
  Statement s(c, "SELECT sample_id FROM items WHERE item_id = ?");
  s.bind(1, item_id);
  if (!s.step()) return std::nullopt;
  f.sample_id = s.text(0);
  for (auto& st : item_statuses(c, f))
    if (st.item_id == item_id) return st;
  return std::nullopt;
}

int add_correction(Connection& c, const std::string& item_id, const std::string& reviewer,
                   const std::string& content_json, const std::string& note) {
  if (!item_exists(c, item_id)) throw ReviewError("unknown item '" + item_id + "'");
  if (!valid_name(reviewer)) throw ReviewError("reviewer name '" + reviewer + "' is not valid");
  if (!json::accept(content_json)) throw ReviewError("the correction of '" + item_id + "' is not valid JSON");
  Transaction tx(c);
  const int next = current_version_no(c, item_id).value_or(0) + 1;
  Statement s(c,
              "INSERT INTO item_versions(item_id, version_no, origin, content, draft_status, attempts, drafter, model, "
              "server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, author, note) "
              "VALUES(?, ?, 'corrected', ?, 'passed', 0, 'reviewer', '', '', '{}', '', '', '[]', '', ?, ?)");
  s.bind(1, item_id).bind(2, next).bind(3, json::parse(content_json).dump()).bind(4, reviewer).bind(5, note).run();
  Statement r(c, "INSERT OR IGNORE INTO reviewers(name) VALUES(?)");
  r.bind(1, reviewer).run();
  tx.commit();
  return next;
}

void request_regeneration(Connection& c, const std::string& item_id, const std::string& reviewer,
                          const std::string& note) {
  const auto cur = current_version_no(c, item_id);
  if (!cur) throw ReviewError("unknown or undrafted item '" + item_id + "'");
  Statement s(c,
              "INSERT OR REPLACE INTO regeneration_requests(item_id, version_no, reviewer, note, requested_at, "
              "new_version_no) VALUES(?, ?, ?, ?, strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), NULL)");
  s.bind(1, item_id).bind(2, *cur).bind(3, reviewer).bind(4, note).run();
}

std::vector<RegenerationRequest> open_regeneration_requests(Connection& c) {
  Statement s(c, "SELECT item_id, version_no, reviewer, note, requested_at FROM regeneration_requests "
                 "WHERE new_version_no IS NULL ORDER BY item_id");
  std::vector<RegenerationRequest> out;
  while (s.step()) out.push_back({s.text(0), s.integer(1), s.text(2), s.text(3), s.text(4)});
  return out;
}

void close_regeneration_request(Connection& c, const std::string& item_id, int new_version_no) {
  Statement s(c, "UPDATE regeneration_requests SET new_version_no = ? WHERE item_id = ? AND new_version_no IS NULL");
  s.bind(1, new_version_no).bind(2, item_id).run();
}

MergeReport merge_decisions(Connection& into, const std::string& other_path) {
  MergeReport rep;
  Statement attach(into, "ATTACH DATABASE ? AS other");
  attach.bind(1, other_path).run();
  struct Detach {
    Connection& c;
    ~Detach() {
      try {
        c.exec("DETACH DATABASE other");
      } catch (...) {
      }
    }
  } detach{into};
  Transaction tx(into);
  // Corrections made in the copy: versions this database lacks.
  {
    Statement s(into,
                "SELECT o.item_id, o.version_no, o.content, m.content FROM other.item_versions o "
                "LEFT JOIN main.item_versions m ON m.item_id = o.item_id AND m.version_no = o.version_no "
                "WHERE o.origin = 'corrected' ORDER BY o.item_id, o.version_no");
    std::vector<std::pair<std::string, int>> missing;
    while (s.step()) {
      if (s.is_null(3)) missing.emplace_back(s.text(0), s.integer(1));
      else if (s.text(2) != s.text(3))
        rep.conflicts.push_back(s.text(0) + " version " + std::to_string(s.integer(1)) +
                                ": corrected differently in both databases (kept this one's)");
    }
    for (const auto& [item, v] : missing) {
      Statement ins(into,
                    "INSERT INTO main.item_versions(item_id, version_no, origin, content, draft_status, attempts, "
                    "drafter, model, server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, "
                    "author, note, created_at) SELECT item_id, version_no, origin, content, draft_status, attempts, "
                    "drafter, model, server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, "
                    "author, note, created_at FROM other.item_versions WHERE item_id = ? AND version_no = ?");
      ins.bind(1, item).bind(2, v).run();
      ++rep.corrections_appended;
    }
  }
  {
    Statement s(into, "INSERT OR IGNORE INTO main.reviewers(name, registered_at) SELECT name, registered_at FROM other.reviewers");
    s.run();
  }
  std::vector<Decision> theirs;
  {
    Statement s(into, std::string("SELECT ") + kDecisionColumns + " FROM other.decisions ORDER BY decision_id");
    while (s.step()) theirs.push_back(read_decision(s));
  }
  for (auto& d : theirs) {
    Statement have(into, "SELECT 1 FROM main.decisions WHERE uid = ?");
    have.bind(1, d.uid);
    if (have.step()) {
      ++rep.already_present;
      continue;
    }
    Statement conflict(into,
                       "SELECT verdict FROM main.decisions WHERE item_id = ? AND version_no = ? AND reviewer = ? "
                       "AND audit = ? AND verdict != ? LIMIT 1");
    conflict.bind(1, d.item_id).bind(2, d.version_no).bind(3, d.reviewer).bind(4, d.audit ? 1 : 0).bind(5, d.verdict);
    if (conflict.step())
      rep.conflicts.push_back(d.item_id + " version " + std::to_string(d.version_no) + ", reviewer " + d.reviewer +
                              ": " + conflict.text(0) + " here, " + d.verdict + " in " + other_path);
    Statement item(into, "SELECT 1 FROM main.items WHERE item_id = ?");
    item.bind(1, d.item_id);
    if (!item.step()) {
      rep.conflicts.push_back(d.item_id + ": not an item of this database (decision skipped)");
      continue;
    }
    insert_decision(into, d);
    ++rep.appended;
  }
  tx.commit();
  return rep;
}

}  // namespace covlm::db
