#include "db/review_db.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <mutex>
#include <set>

#include <nlohmann/json.hpp>

#include "builder/layers/layer.h"
#include "builder/paths.h"
#include "builder/util/sha256.h"
#include "builder/util/utf8.h"
#include "db/audit_db.h"
#include "db/review_retractions.h"

namespace covlm::db {
namespace {

using json = nlohmann::json;

std::string lower(std::string s) {
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return s;
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string out;
  for (size_t i = 0; i < v.size(); ++i) out += (i ? sep : "") + v[i];
  return out;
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

// What a decision on one version needs to know about it.
struct VersionFacts {
  std::string sha256, draft_status;
  std::vector<std::string> failed_checks;
};

std::optional<VersionFacts> version_facts(Connection& c, const std::string& item_id, int version_no) {
  Statement s(c, "SELECT version_id, content, draft_status FROM item_versions WHERE item_id = ? AND version_no = ?");
  s.bind(1, item_id).bind(2, version_no);
  if (!s.step()) return std::nullopt;
  VersionFacts f{content_sha256(s.text(1)), s.text(2), {}};
  Statement k(c, "SELECT check_name FROM check_results WHERE version_id = ? AND passed = 0 ORDER BY rowid");
  k.bind(1, s.int64(0));
  while (k.step()) f.failed_checks.push_back(k.text(0));
  return f;
}

// Levenshtein distance, stopping early once it exceeds `limit`.
size_t edit_distance(const std::string& a, const std::string& b, size_t limit) {
  if (a.size() > b.size() + limit || b.size() > a.size() + limit) return limit + 1;
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    size_t best = cur[0];
    for (size_t j = 1; j <= b.size(); ++j) {
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
      best = std::min(best, cur[j]);
    }
    if (best > limit) return limit + 1;
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

// A registered name the new one is probably a typo or a case variant of.
std::optional<std::string> similar_reviewer(const std::vector<std::string>& known, const std::string& name) {
  for (const auto& k : known)
    if (k != name && (lower(k) == lower(name) || edit_distance(lower(k), lower(name), 2) <= 2)) return k;
  return std::nullopt;
}

std::string name_rule(const std::string& name) {
  return "reviewer name '" + name + "': expected 1-64 letters, digits, '.', '_' or '-'";
}

std::string unknown_reviewer_message(const std::vector<std::string>& known, const std::string& name) {
  std::string m = "reviewer '" + name + "' is not registered";
  if (const auto s = similar_reviewer(known, name)) m += " (did you mean '" + *s + "'?)";
  m += known.empty() ? std::string("; no reviewer is registered yet")
                     : "; registered: " + join(known, ", ");
  return m + "; register with `covlm review register " + name + "` or pass --new-reviewer";
}

struct PendingConflict {
  std::string item_id;
  int version_no = 0;
  std::string reviewer;
  bool audit = false;
  std::string kind, detail;
};

// Stores conflicts found by a merge or an import; a later decision (not itself merged or
// imported) resolves each.
void store_conflicts(Connection& c, const std::vector<PendingConflict>& found) {
  if (found.empty()) return;
  Statement last(c, "SELECT COALESCE(MAX(decision_id), 0), strftime('%Y-%m-%dT%H:%M:%fZ', 'now') FROM main.decisions");
  last.step();
  const int64_t after = last.int64(0);
  const std::string at = last.text(1);
  Statement ins(c, "INSERT OR IGNORE INTO main.review_conflicts(item_id, version_no, reviewer, audit, kind, detail, "
                   "after_decision_id, detected_at) VALUES(?, ?, ?, ?, ?, ?, ?, ?)");
  for (const auto& f : found) {
    ResetGuard g(ins);
    ins.bind(1, f.item_id).bind(2, f.version_no).bind(3, f.reviewer).bind(4, f.audit ? 1 : 0).bind(5, f.kind);
    ins.bind(6, f.detail).bind(7, after).bind(8, at).run();
  }
}

// The same reviewer's other, still counted verdict on the same version ("" when none).
std::string contradicting_verdict(Connection& c, const Decision& d) {
  Statement s(c, "SELECT verdict FROM main.decisions x WHERE item_id = ? AND version_no = ? AND reviewer = ? "
                 "AND audit = ? AND verdict != ? AND NOT EXISTS (SELECT 1 FROM main.decision_retractions r "
                 "WHERE r.decision_uid = x.uid) ORDER BY decided_at DESC, uid DESC LIMIT 1");
  s.bind(1, d.item_id).bind(2, d.version_no).bind(3, d.reviewer).bind(4, d.audit ? 1 : 0).bind(5, d.verdict);
  return s.step() ? s.text(0) : std::string();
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
  d.content_sha256 = s.text(12);
  d.override_checks = s.text(13);
  return d;
}

constexpr const char* kDecisionColumns =
    "decision_id, uid, item_id, version_no, reviewer, round, verdict, categories, note, source, decided_at, audit, "
    "content_sha256, override_checks";

std::map<std::string, std::string> category_lookup(Connection& c) {
  std::map<std::string, std::string> m;
  for (const auto& k : issue_categories(c)) {
    m[std::to_string(k.number)] = k.key;
    m[k.key] = k.key;
    m[lower(k.label)] = k.key;
  }
  return m;
}

struct ValidationContext {
  std::map<std::string, std::string> categories;
  std::vector<std::string> reviewers;  // registered, sorted
  std::set<std::string> to_register;   // new names of this batch (new_reviewer)
  FieldLimits limits;
  std::string now, latest_allowed;     // the clock, and the newest decided_at accepted
};

ValidationContext validation_context(Connection& c) {
  ValidationContext vc{category_lookup(c), reviewers(c), {}, field_limits(c), now_utc(c), ""};
  Statement s(c, "SELECT strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?)");
  s.bind(1, "+" + std::to_string(kClockSkewSeconds) + " seconds");
  s.step();
  vc.latest_allowed = s.text(0);
  return vc;
}

std::string version_created_at(Connection& c, const std::string& item_id, int version_no) {
  Statement s(c, "SELECT created_at FROM item_versions WHERE item_id = ? AND version_no = ?");
  s.bind(1, item_id).bind(2, version_no);
  return s.step() ? s.text(0) : std::string();
}

// The uid the toolkit gave before uids were bound to the judged text's hash (kept so that files
// exported then still import: it too is computed from the row, so it cannot be borrowed).
std::string legacy_decision_uid(const Decision& d, const std::string& decided_at_as_written) {
  return sha256_hex(json::array({d.item_id, d.version_no, d.reviewer, d.verdict, d.categories, d.note,
                                 decided_at_as_written, d.audit})
                        .dump());
}

// A time field of an imported decision in canonical form; throws naming the field.
std::string checked_time(const char* field, const std::string& raw, const ValidationContext& vc) {
  std::string why;
  const auto t = canonical_utc(raw, &why);
  if (!t) throw ReviewError(std::string("field '") + field + "': '" + raw + "': " + why);
  if (*t > vc.latest_allowed)
    throw ReviewError(std::string("field '") + field + "': " + *t + " is in the future (the clock says " + vc.now +
                      ", " + std::to_string(kClockSkewSeconds) + " s of skew allowed)");
  return *t;
}

void check_length(const char* field, const std::string& text, size_t limit, const std::string& item_id) {
  const size_t n = utf8_length(text);
  if (n > limit)
    throw ReviewError("field '" + std::string(field) + "' of the decision on '" + item_id + "': " + std::to_string(n) +
                      " characters, the limit is " + std::to_string(limit) + " (the rules file's limits)");
}

// Checks one decision and resolves its defaults; writes nothing. Throws ReviewError.
Decision validate(Connection& c, const DecisionInput& in, ValidationContext& vc) {
  if (!in.retracted_at.empty() && in.audit)
    throw ReviewError("field 'retracted_at': audit decisions on '" + in.item_id + "' are never retracted");
  check_length("note", in.note, vc.limits.note_max_chars, in.item_id);
  check_length("override_checks", in.override_checks, vc.limits.note_max_chars, in.item_id);
  std::string why;
  if (!parse_item_id(in.item_id, &why)) throw ReviewError(why);
  if (!item_exists(c, in.item_id)) throw ReviewError("unknown item '" + in.item_id + "'");
  if (!valid_reviewer_name(in.reviewer)) throw ReviewError(name_rule(in.reviewer));
  if (!std::binary_search(vc.reviewers.begin(), vc.reviewers.end(), in.reviewer)) {
    if (!in.new_reviewer) throw ReviewError(unknown_reviewer_message(vc.reviewers, in.reviewer));
    vc.to_register.insert(in.reviewer);
  }
  const auto cur = current_version_no(c, in.item_id);
  if (!cur) throw ReviewError("item '" + in.item_id + "' has no drafted version to review yet");
  Decision d;
  d.item_id = in.item_id;
  // The audit judges the text as first drafted, never a later version.
  d.version_no = in.version_no.value_or(in.audit ? 1 : *cur);
  if (d.version_no < 1 || d.version_no > *cur)
    throw ReviewError("item '" + in.item_id + "' has no version " + std::to_string(d.version_no) +
                      " (versions 1-" + std::to_string(*cur) + ")");
  if (in.audit) {
    if (d.version_no != 1)
      throw ReviewError("an audit decision on '" + in.item_id + "' judges version 1 (the first draft), not version " +
                        std::to_string(d.version_no));
    if (!is_in_audit_sample(c, in.item_id))
      throw ReviewError("item '" + in.item_id + "' is in no audit sample (covlm audit sample --list shows them)");
  }
  const VersionFacts facts = *version_facts(c, in.item_id, d.version_no);
  if (in.content_sha256 && *in.content_sha256 != facts.sha256)
    throw ReviewError("the decision on '" + in.item_id + "' version " + std::to_string(d.version_no) +
                      " judged text with SHA-256 " + (in.content_sha256->empty() ? "(none)" : *in.content_sha256) +
                      ", but that version's text has " + facts.sha256);
  d.content_sha256 = facts.sha256;
  d.reviewer = in.reviewer;
  d.round = d.version_no;
  d.verdict = verdict_name(in.verdict);
  std::set<std::string> seen;
  for (const auto& raw : in.categories) {
    auto it = vc.categories.find(lower(raw));
    if (it == vc.categories.end())
      throw ReviewError("unknown issue category '" + raw + "' (expected " + issue_category_help() + ")");
    if (seen.insert(it->second).second) d.categories.push_back(it->second);
  }
  if (in.verdict == Verdict::Reject && d.categories.empty())
    throw ReviewError("a reject of '" + in.item_id + "' needs at least one issue category");
  if (in.verdict == Verdict::Pass && !d.categories.empty())
    throw ReviewError("a pass of '" + in.item_id + "' cannot carry issue categories");
  // Only the main review's pass lets text into the release; the audit judges first drafts as
  // they are, failing checks included.
  const bool failing = facts.draft_status != "passed";
  if (in.verdict == Verdict::Pass && !in.audit && failing) {
    if (std::all_of(in.override_checks.begin(), in.override_checks.end(),
                    [](char ch) { return std::isspace(static_cast<unsigned char>(ch)) != 0; }))
      throw ReviewError("'" + in.item_id + "' version " + std::to_string(d.version_no) +
                        (facts.draft_status == "unchecked" ? std::string(" has not been checked")
                                                           : " fails its checks (" + join(facts.failed_checks, ", ") + ")") +
                        ": a pass needs --override-checks \"why\"");
    d.override_checks = in.override_checks;
  }
  d.note = in.note;
  d.source = in.source;
  d.audit = in.audit;
  // A decision is dated: one older than the text it judged, or from the future, is not what the
  // reviewer did, and would win or lose the latest-decision order for the wrong reason.
  d.decided_at = in.decided_at.empty() ? vc.now : checked_time("decided_at", in.decided_at, vc);
  if (const std::string created = version_created_at(c, d.item_id, d.version_no); d.decided_at < created)
    throw ReviewError("field 'decided_at': " + d.decided_at + " is before version " + std::to_string(d.version_no) +
                      " of '" + d.item_id + "' was written (" + created + ")");
  if (!in.retracted_at.empty()) {
    d.retracted_at = checked_time("retracted_at", in.retracted_at, vc);
    if (d.retracted_at < d.decided_at)
      throw ReviewError("field 'retracted_at': " + d.retracted_at + " is before the decision (" + d.decided_at + ")");
  }
  d.uid = decision_uid(d);
  if (!in.uid.empty() && in.uid != d.uid) {
    if (in.decided_at.empty())
      throw ReviewError("field 'uid': a uid is computed from the decision, its time included; this row has no decided_at");
    if (in.uid != legacy_decision_uid(d, in.decided_at))
      throw ReviewError("field 'uid': " + in.uid + " is not this decision's (its item, text, reviewer, verdict, "
                        "categories, note, time and audit flag give " + d.uid + ")");
  }
  return d;
}

// Without a time, a row is the decision already stored with the same content, if there is one:
// importing the same undated rows again, in any order or beside new ones, adds nothing.
bool same_decision_stored(Connection& c, const Decision& d) {
  Statement s(c, "SELECT 1 FROM decisions WHERE item_id = ? AND content_sha256 = ? AND reviewer = ? AND verdict = ? "
                 "AND categories = ? AND note = ? AND audit = ? LIMIT 1");
  s.bind(1, d.item_id).bind(2, d.content_sha256).bind(3, d.reviewer).bind(4, d.verdict);
  s.bind(5, json(d.categories).dump()).bind(6, d.note).bind(7, d.audit ? 1 : 0);
  return s.step();
}

bool audit_decision_taken(Connection& c, const std::string& item_id, const std::string& reviewer) {
  Statement s(c, "SELECT 1 FROM main.decisions WHERE item_id = ? AND reviewer = ? AND audit = 1 LIMIT 1");
  s.bind(1, item_id).bind(2, reviewer);
  return s.step();
}

bool adjudicated_by(Connection& c, const std::string& item_id, const std::string& reviewer) {
  Statement s(c, "SELECT 1 FROM main.audit_adjudications WHERE item_id = ? AND adjudicator = ? LIMIT 1");
  s.bind(1, item_id).bind(2, reviewer);
  return s.step();
}

bool uid_stored(Connection& c, const std::string& uid) {
  Statement s(c, "SELECT 1 FROM decisions WHERE uid = ?");
  s.bind(1, uid);
  return s.step();
}

void insert_decision(Connection& c, Decision& d, const char* schema = "main") {
  Statement s(c, std::string("INSERT INTO ") + schema +
                     ".decisions(uid, item_id, version_no, reviewer, round, verdict, categories, note, source, "
                     "decided_at, audit, content_sha256, override_checks) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?)");
  s.bind(1, d.uid).bind(2, d.item_id).bind(3, d.version_no).bind(4, d.reviewer).bind(5, d.round);
  s.bind(6, d.verdict).bind(7, json(d.categories).dump()).bind(8, d.note).bind(9, d.source).bind(10, d.decided_at);
  s.bind(11, d.audit ? 1 : 0).bind(12, d.content_sha256).bind(13, d.override_checks).run();
  d.decision_id = c.last_insert_rowid();
}

void insert_reviewer(Connection& c, const std::string& name) {
  Statement s(c, "INSERT OR IGNORE INTO reviewers(name) VALUES(?)");
  s.bind(1, name).run();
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

void migrate_review_v5(Connection& c) {
  {
    Statement s(c, "INSERT OR IGNORE INTO issue_categories(number, key, label) VALUES(?, ?, ?)");
    for (const auto& k : kIssueCategories) {
      ResetGuard g(s);
      s.bind(1, k.number).bind(2, k.key).bind(3, k.label).run();
    }
  }
  // Like the other steps, safe to run on a file that already has some of it (a database whose
  // user_version was set back, or one that a newer toolkit migrated).
  for (const char* column : {"content_sha256", "override_checks"}) {
    Statement has(c, "SELECT 1 FROM pragma_table_info('decisions') WHERE name = ?");
    has.bind(1, column);
    if (!has.step()) c.exec(std::string("ALTER TABLE decisions ADD COLUMN ") + column + " TEXT NOT NULL DEFAULT ''");
  }
  c.exec(R"sql(
CREATE TABLE IF NOT EXISTS review_conflicts(
  conflict_id INTEGER PRIMARY KEY,
  item_id TEXT NOT NULL,
  version_no INTEGER NOT NULL,
  reviewer TEXT NOT NULL,
  audit INTEGER NOT NULL,
  kind TEXT NOT NULL CHECK(kind IN ('decision', 'correction')),
  detail TEXT NOT NULL,
  after_decision_id INTEGER NOT NULL,
  detected_at TEXT NOT NULL,
  UNIQUE(item_id, version_no, reviewer, audit, kind));
)sql");
  c.exec(audit_schema());
  // Decisions from before v5 judged the version they name; its text is what they saw.
  std::vector<std::pair<int64_t, std::string>> hashes;
  {
    Statement s(c, "SELECT d.decision_id, v.content FROM decisions d JOIN item_versions v "
                   "ON v.item_id = d.item_id AND v.version_no = d.version_no");
    while (s.step()) hashes.emplace_back(s.int64(0), content_sha256(s.text(1)));
  }
  Statement u(c, "UPDATE decisions SET content_sha256 = ? WHERE decision_id = ? AND content_sha256 = ''");
  for (const auto& [id, h] : hashes) {
    ResetGuard g(u);
    u.bind(1, h).bind(2, id).run();
  }
}

std::string decision_uid(const Decision& d) {
  return sha256_hex(
      json::array({d.item_id, d.content_sha256, d.reviewer, d.verdict, d.categories, d.note, d.decided_at, d.audit})
          .dump());
}

void migrate_review_v9(Connection& c) {
  std::vector<std::pair<std::string, std::string>> renamed;  // old uid -> new uid
  {
    Statement s(c, std::string("SELECT ") + kDecisionColumns + " FROM decisions ORDER BY decision_id");
    std::set<std::string> taken;
    while (s.step()) {
      const Decision d = read_decision(s);
      const std::string uid = decision_uid(d);
      // Two stored decisions with one content (the same text judged the same way at the same
      // instant) keep their old uids rather than collide.
      if (uid != d.uid && taken.insert(uid).second) renamed.emplace_back(d.uid, uid);
    }
  }
  c.exec("PRAGMA defer_foreign_keys = ON");
  Statement u(c, "UPDATE decisions SET uid = ?2 WHERE uid = ?1 AND NOT EXISTS (SELECT 1 FROM decisions WHERE uid = ?2)");
  Statement r(c, "UPDATE decision_retractions SET decision_uid = ?2 WHERE decision_uid = ?1");
  for (const auto& [from, to] : renamed) {
    ResetGuard g(u), h(r);
    u.bind(1, from).bind(2, to).run();
    if (c.changes() > 0) r.bind(1, from).bind(2, to).run();
  }
}

FieldLimits field_limits(Connection& c) {
  std::filesystem::path path = default_rules_path();
  {
    Statement s(c, "SELECT value FROM meta WHERE key = 'rules_version'");
    if (s.step()) {
      const std::filesystem::path named = templates_dir() / (s.text(0) + ".json");
      std::error_code ec;
      if (s.text(0).find('/') == std::string::npos && std::filesystem::is_regular_file(named, ec)) path = named;
    }
  }
  // Read once per file and process: the window records a decision per key press.
  static std::mutex m;
  static std::map<std::string, FieldLimits> loaded;
  const std::lock_guard<std::mutex> lock(m);
  auto it = loaded.find(path.string());
  if (it == loaded.end()) it = loaded.emplace(path.string(), load_rules(path).limits).first;
  return it->second;
}

const char* review_status_name(ReviewStatus s) {
  switch (s) {
    case ReviewStatus::Undrafted: return "undrafted";
    case ReviewStatus::Pending: return "pending";
    case ReviewStatus::Pass: return "pass";
    case ReviewStatus::Reject: return "reject";
    case ReviewStatus::Regenerating: return "regenerating";
    case ReviewStatus::Conflict: return "conflict";
  }
  return "?";
}

namespace {
constexpr std::array<ReviewStatus, 6> kReviewStatuses = {ReviewStatus::Undrafted, ReviewStatus::Pending,
                                                         ReviewStatus::Pass,      ReviewStatus::Reject,
                                                         ReviewStatus::Regenerating, ReviewStatus::Conflict};
}

std::optional<ReviewStatus> parse_review_status(std::string_view name) {
  for (const auto s : kReviewStatuses)
    if (name == review_status_name(s)) return s;
  return std::nullopt;
}

std::string review_status_names() {
  std::string out;
  for (const auto s : kReviewStatuses) out += (out.empty() ? "" : ", ") + std::string(review_status_name(s));
  return out;
}

ReviewStatus require_review_status(std::string_view name) {
  if (auto s = parse_review_status(name)) return *s;
  throw ReviewError("unknown review status '" + std::string(name) + "' (expected " + review_status_names() + ")");
}

std::string issue_category_numbers() {
  return std::to_string(kIssueCategories.front().number) + "-" + std::to_string(kIssueCategories.back().number);
}

std::string issue_category_help() {
  std::string keys;
  for (const auto& k : kIssueCategories) keys += (keys.empty() ? "" : ", ") + std::string(k.key);
  return issue_category_numbers() + " or " + keys;
}

const char* verdict_name(Verdict v) { return v == Verdict::Pass ? "pass" : "reject"; }

std::string content_sha256(const std::string& content_json) { return sha256_hex(content_json); }

bool valid_reviewer_name(const std::string& n) {
  return !n.empty() && n.size() <= 64 && std::all_of(n.begin(), n.end(), [](char ch) {
    return std::isalnum(static_cast<unsigned char>(ch)) || ch == '.' || ch == '_' || ch == '-';
  });
}

std::vector<IssueCategory> issue_categories(Connection& c) {
  Statement s(c, "SELECT number, key, label FROM issue_categories ORDER BY number");
  std::vector<IssueCategory> out;
  while (s.step()) out.push_back({s.integer(0), s.text(1), s.text(2)});
  return out;
}

std::string category_key(Connection& c, const std::string& v) {
  const auto m = category_lookup(c);
  auto it = m.find(lower(v));
  if (it == m.end()) throw ReviewError("unknown issue category '" + v + "' (expected " + issue_category_help() + ")");
  return it->second;
}

void register_reviewer(Connection& c, const std::string& name, bool allow_similar) {
  if (!valid_reviewer_name(name)) throw ReviewError(name_rule(name));
  const auto known = reviewers(c);
  if (std::binary_search(known.begin(), known.end(), name)) return;
  if (!allow_similar)
    if (const auto s = similar_reviewer(known, name))
      throw ReviewError("reviewer '" + name + "' is close to the registered '" + *s +
                        "'; if this is a different person, pass --new-reviewer");
  insert_reviewer(c, name);
}

std::vector<std::string> reviewers(Connection& c) {
  Statement s(c, "SELECT name FROM reviewers ORDER BY name");
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.text(0));
  return out;
}

void require_reviewer(Connection& c, const std::string& name) {
  if (!valid_reviewer_name(name)) throw ReviewError(name_rule(name));
  const auto known = reviewers(c);
  if (!std::binary_search(known.begin(), known.end(), name)) throw ReviewError(unknown_reviewer_message(known, name));
}

Decision record_decision(Connection& c, const DecisionInput& in) {
  auto out = record_decisions(c, {in});
  if (out.empty()) throw ReviewError("decision " + in.uid + " on '" + in.item_id + "' is already stored");
  return out[0];
}

namespace {

// Validates a batch: the decisions to write (uids already stored, or twice in the batch, are
// counted in `present`) and one error line per bad input.
struct PendingRetraction {
  Retraction r;
  std::string where;
};

std::vector<Decision> prepare(Connection& c, const std::vector<DecisionInput>& ds, ValidationContext& vc,
                              std::vector<std::string>& errors, int64_t& present,
                              std::vector<PendingRetraction>& retractions) {
  std::vector<Decision> out;
  std::set<std::string> uids, auditor_items;
  out.reserve(ds.size());
  for (const auto& in : ds) {
    try {
      if (!in.retracted_at.empty() && in.decided_at.empty())
        throw ReviewError("field 'retracted_at': a retraction needs the decision's decided_at");
      Decision d = validate(c, in, vc);
      if (!d.retracted_at.empty())
        retractions.push_back({{d.uid, d.item_id, d.reviewer, d.retracted_at, in.source}, in.where});
      const bool stored =
          uid_stored(c, d.uid) || (in.decided_at.empty() && in.source == "import" && same_decision_stored(c, d));
      if (stored || !uids.insert(d.uid).second) {
        ++present;
        continue;
      }
      // One blind verdict per auditor and item: a second one (after reading the other's, say)
      // would let the audit's figures follow whatever was decided last.
      if (d.audit && (audit_decision_taken(c, d.item_id, d.reviewer) || !auditor_items.insert(d.item_id + "\n" + d.reviewer).second))
        throw ReviewError(d.reviewer + " already gave an audit verdict on '" + d.item_id +
                          "'; an auditor judges an item once (audit decisions are never retracted)");
      if (d.audit && adjudicated_by(c, d.item_id, d.reviewer))
        throw ReviewError(d.reviewer + " adjudicated '" + d.item_id + "' and cannot also audit it");
      out.push_back(std::move(d));
    } catch (const ReviewError& e) {
      errors.push_back(in.where.empty() ? e.what() : in.where + ": " + e.what());
    }
  }
  return out;
}

}  // namespace

std::vector<std::string> decision_errors(Connection& c, const std::vector<DecisionInput>& ds) {
  ValidationContext vc = validation_context(c);
  std::vector<std::string> errors;
  int64_t present = 0;
  std::vector<PendingRetraction> retractions;
  prepare(c, ds, vc, errors, present, retractions);
  return errors;
}

std::vector<Decision> record_decisions(Connection& c, const std::vector<DecisionInput>& ds, int64_t* already_present,
                                       int64_t* retracted) {
  Transaction tx(c);
  ValidationContext vc = validation_context(c);
  std::vector<std::string> errors;
  int64_t present = 0;
  std::vector<PendingRetraction> retractions;
  std::vector<Decision> out = prepare(c, ds, vc, errors, present, retractions);
  auto fail_if_errors = [&] {
    if (!errors.empty())
      throw ReviewError(errors.size() == 1 ? errors[0]
                                           : std::to_string(errors.size()) + " bad decisions, none recorded:\n  " +
                                                 join(errors, "\n  "));
  };
  fail_if_errors();
  for (const auto& name : vc.to_register) register_reviewer(c, name, /*allow_similar=*/true);
  std::vector<PendingConflict> found;
  for (auto& d : out) {
    // A live decision is the reviewer changing their mind; an imported one that contradicts
    // what they decided here is two records disagreeing, which a person settles.
    if (d.source == "import")
      if (const std::string other = contradicting_verdict(c, d); !other.empty())
        found.push_back({d.item_id, d.version_no, d.reviewer, d.audit, "decision",
                         "reviewer " + d.reviewer + ": " + other + " here, " + d.verdict + " imported (decided " +
                             d.decided_at + "); " + d.reviewer + " judges it again to resolve"});
    insert_decision(c, d);
  }
  // After the decisions, so a retraction of one imported in the same file finds it.
  int64_t added = 0;
  for (const auto& p : retractions) {
    try {
      added += append_retraction(c, p.r) ? 1 : 0;
    } catch (const ReviewError& e) {
      errors.push_back(p.where.empty() ? e.what() : p.where + ": " + e.what());
    }
  }
  fail_if_errors();
  store_conflicts(c, found);
  tx.commit();
  if (already_present) *already_present = present;
  if (retracted) *retracted = added;
  return out;
}

std::vector<Decision> decisions(Connection& c, const std::string& item_id, bool audit) {
  Statement s(c, std::string("SELECT ") + kDecisionColumns +
                     " FROM decisions WHERE (?1 = '' OR item_id = ?1) AND audit = ?2 ORDER BY decision_id");
  s.bind(1, item_id).bind(2, audit ? 1 : 0);
  std::vector<Decision> out;
  while (s.step()) out.push_back(read_decision(s));
  if (!audit) {
    std::map<std::string, std::string> when;
    for (auto& r : retractions(c, item_id)) when[r.decision_uid] = std::move(r.retracted_at);
    for (auto& d : out)
      if (const auto it = when.find(d.uid); it != when.end()) d.retracted_at = it->second;
  }
  return out;
}

namespace {

struct LatestDecision {
  std::string verdict;
  std::vector<std::string> categories;
  bool override_checks = false;
};
// item -> reviewer -> their latest main-review decision on the item's current version
using LatestMap = std::map<std::string, std::map<std::string, LatestDecision>>;

constexpr const char* kUnresolvedConflicts =
    "SELECT c.item_id, c.version_no, c.reviewer, c.kind, c.detail, c.audit FROM review_conflicts c "
    "WHERE (?1 = '' OR c.item_id = ?1) AND NOT EXISTS (SELECT 1 FROM decisions d WHERE d.item_id = c.item_id "
    "AND d.audit = c.audit AND d.decision_id > c.after_decision_id AND d.source NOT IN ('merge', 'import') AND ("
    "(c.kind = 'decision' AND d.reviewer = c.reviewer AND d.version_no = c.version_no) OR "
    "(c.kind = 'correction' AND d.version_no = (SELECT MAX(version_no) FROM item_versions v WHERE v.item_id = c.item_id))))"
    // A verdict conflict on a version that has since been superseded no longer matters.
    " AND NOT (c.kind = 'decision' AND c.audit = 0 AND c.version_no < "
    "(SELECT MAX(version_no) FROM item_versions v WHERE v.item_id = c.item_id)) ORDER BY c.conflict_id";

std::vector<ItemStatus> statuses_and_latest(Connection& c, const StatusFilter& f, LatestMap& latest) {
  if (!f.status.empty()) require_review_status(f.status);
  std::vector<ItemStatus> out;
  std::map<std::string, size_t> index;
  std::vector<std::string> hashes;  // of each item's current text
  {
    Statement s(c,
                "SELECT i.item_id, i.layer, i.sample_id, i.template_id, fr.split, "
                "COALESCE(v.version_no, 0), COALESCE(v.origin, ''), COALESCE(v.draft_status, ''), v.content "
                "FROM items i JOIN frames fr ON fr.sample_id = i.sample_id "
                "LEFT JOIN item_versions v ON v.item_id = i.item_id AND v.version_no = "
                "(SELECT MAX(version_no) FROM item_versions w WHERE w.item_id = i.item_id) "
                "WHERE (?1 = '' OR i.layer = ?1) AND (?2 = '' OR fr.split = ?2) AND (?3 = '' OR i.template_id = ?3) "
                "AND (?4 = '' OR i.sample_id = ?4) ORDER BY i.sample_id, i.layer, i.position");
    s.bind(1, f.layer).bind(2, f.split).bind(3, f.template_id).bind(4, f.sample_id);
    while (s.step()) {
      ItemStatus st;
      st.item_id = s.text(0);
      st.layer = s.text(1);
      st.sample_id = s.text(2);
      st.template_id = s.text(3);
      st.split = s.text(4);
      st.version_no = s.integer(5);
      st.origin = s.text(6);
      st.draft_status = s.text(7);
      st.code = st.version_no ? ReviewStatus::Pending : ReviewStatus::Undrafted;
      index[st.item_id] = out.size();
      out.push_back(std::move(st));
      hashes.push_back(s.is_null(8) ? std::string() : content_sha256(s.text(8)));
    }
  }
  {
    // One frame's status (the window, a sheet) must not read every decision of the database.
    Statement s(c, "SELECT d.item_id, d.content_sha256, d.reviewer, d.verdict, d.categories, d.override_checks "
                   "FROM decisions d WHERE d.audit = 0 AND "
                   "(?1 = '' OR d.item_id IN (SELECT item_id FROM items WHERE sample_id = ?1)) "
                   // A retracted decision (db/review_retractions.h) no longer counts.
                   "AND NOT EXISTS (SELECT 1 FROM decision_retractions r WHERE r.decision_uid = d.uid) "
                   // Latest by when it was decided, not when it arrived here (an import or merge
                   // brings old decisions late); the uid breaks ties the same way in every copy.
                   "ORDER BY d.decided_at, d.uid");
    s.bind(1, f.sample_id);
    while (s.step()) {
      // A decision judges text: it counts for the current version when that is the text it
      // judged, so a regenerated draft identical to a rejected one is still rejected.
      auto it = index.find(s.text(0));
      if (it == index.end() || hashes[it->second] != s.text(1)) continue;
      latest[s.text(0)][s.text(2)] = {s.text(3), json::parse(s.text(4)).get<std::vector<std::string>>(),
                                      !s.text(5).empty()};
    }
  }
  std::set<std::string> regenerating, conflicted;
  for (const auto& r : open_regeneration_requests(c)) regenerating.insert(r.item_id + "#" + std::to_string(r.version_no));
  {
    Statement s(c, kUnresolvedConflicts);
    s.bind(1, "");
    while (s.step())
      if (s.integer(5) == 0) conflicted.insert(s.text(0));
  }
  for (auto& st : out) {
    if (auto it = latest.find(st.item_id); it != latest.end()) {
      st.decisions = static_cast<int>(it->second.size());
      bool rejected = false;
      for (const auto& [who, d] : it->second) {
        rejected = rejected || d.verdict == "reject";
        st.overrides += d.verdict == "pass" && d.override_checks;
      }
      // A pass of a version that fails its checks counts only with an override (a pass recorded
      // before the checks were rerun, or before overrides existed, does not let it out).
      const bool pass_holds = st.draft_status == "passed" || st.overrides > 0;
      st.code = rejected ? (regenerating.count(st.item_id + "#" + std::to_string(st.version_no)) ? ReviewStatus::Regenerating
                                                                                                : ReviewStatus::Reject)
                : pass_holds ? ReviewStatus::Pass
                             : ReviewStatus::Pending;
    }
    if (st.version_no > 0 && conflicted.count(st.item_id)) st.code = ReviewStatus::Conflict;
    st.status = review_status_name(st.code);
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

}  // namespace

std::vector<ItemStatus> item_statuses(Connection& c, const StatusFilter& f) {
  LatestMap latest;
  return statuses_and_latest(c, f, latest);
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

ReviewSummary review_summary(Connection& c, const StatusFilter& f) {
  ReviewSummary r;
  LatestMap latest;
  r.statuses = statuses_and_latest(c, f, latest);
  r.items = static_cast<int64_t>(r.statuses.size());
  std::set<std::string> kept;
  for (const auto& s : r.statuses) {
    ++r.by_layer_and_status[s.layer][s.status];
    r.overrides += s.overrides;
    kept.insert(s.item_id);
  }
  for (const auto& [item, by] : latest) {
    if (!kept.count(item)) continue;
    for (const auto& [who, d] : by) {
      ++r.by_reviewer[who][d.verdict];
      for (const auto& k : d.categories) ++r.reject_categories[k];
    }
  }
  for (const auto& line : unresolved_conflicts(c))
    if (kept.count(line.substr(0, line.find(' ')))) r.conflicts.push_back(line);
  return r;
}

int add_correction(Connection& c, const std::string& item_id, const std::string& reviewer,
                   const std::string& content_json, const std::string& note) {
  if (!item_exists(c, item_id)) throw ReviewError("unknown item '" + item_id + "'");
  require_reviewer(c, reviewer);
  if (!json::accept(content_json)) throw ReviewError("the correction of '" + item_id + "' is not valid JSON");
  Transaction tx(c);
  const int next = current_version_no(c, item_id).value_or(0) + 1;
  // "unchecked" until the caller stores the check results: a correction is never passed on the
  // strength of checks that did not run.
  Statement s(c,
              "INSERT INTO item_versions(item_id, version_no, origin, content, draft_status, attempts, drafter, model, "
              "server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, author, note) "
              "VALUES(?, ?, 'corrected', ?, 'unchecked', 0, 'reviewer', '', '', '{}', '', '', '[]', '', ?, ?)");
  s.bind(1, item_id).bind(2, next).bind(3, json::parse(content_json).dump()).bind(4, reviewer).bind(5, note).run();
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

std::vector<std::string> request_regenerations(Connection& c, std::vector<std::string> items,
                                               const std::string& reviewer, const std::string& note, bool any_status) {
  require_reviewer(c, reviewer);
  std::set<std::string> open;
  for (const auto& r : open_regeneration_requests(c)) open.insert(r.item_id);
  if (items.empty()) {
    StatusFilter f;
    f.status = review_status_name(ReviewStatus::Reject);
    for (const auto& s : item_statuses(c, f)) items.push_back(s.item_id);
  } else if (!any_status) {
    std::vector<std::string> bad;
    for (const auto& it : items) {
      const auto st = item_status(c, it);
      if (!st) bad.push_back("unknown item '" + it + "'");
      else if (st->code != ReviewStatus::Reject && st->code != ReviewStatus::Regenerating)
        bad.push_back("'" + it + "' is " + st->status + ", not rejected");
    }
    if (!bad.empty())
      throw ReviewError("regeneration redrafts rejected items (--any-status to redraft others): " + join(bad, "; "));
  }
  std::vector<std::string> queued;
  for (const auto& it : items) {
    if (open.count(it)) continue;
    std::string why = note;
    if (why.empty())
      for (const auto& d : decisions(c, it))
        if (d.verdict == "reject" && !d.note.empty()) why = d.note;
    request_regeneration(c, it, reviewer, why);
    queued.push_back(it);
  }
  return queued;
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

std::vector<std::string> unresolved_conflicts(Connection& c, const std::string& item_id) {
  Statement s(c, kUnresolvedConflicts);
  s.bind(1, item_id);
  std::vector<std::string> out;
  while (s.step())
    out.push_back(s.text(0) + " version " + std::to_string(s.integer(1)) + (s.integer(5) ? " (audit)" : "") + ": " +
                  s.text(4));
  return out;
}

namespace {

struct VersionRow {
  int64_t version_id = 0;
  int version_no = 0;
  std::string origin, sha256, author;
};

std::vector<VersionRow> versions_of(Connection& c, const char* schema, const std::string& item_id) {
  Statement s(c, std::string("SELECT version_id, version_no, origin, content, author FROM ") + schema +
                     ".item_versions WHERE item_id = ? ORDER BY version_no");
  s.bind(1, item_id);
  std::vector<VersionRow> out;
  while (s.step()) out.push_back({s.int64(0), s.integer(1), s.text(2), content_sha256(s.text(3)), s.text(4)});
  return out;
}

}  // namespace

namespace {

// A copy is mergeable only when it was built from the same source tree with the same rules: the
// rules' hash, and each shared sequence's keyframes digest (which covers the tree's content).
void require_same_provenance(Connection& into, const std::string& other_path) {
  auto meta = [&](const char* schema, const char* key) {
    Statement s(into, std::string("SELECT value FROM ") + schema + ".meta WHERE key = ?");
    s.bind(1, key);
    return s.step() ? s.text(0) : std::string();
  };
  for (const char* key : {"rules_sha256", "split_sha256", "templates_sha256"})
    if (meta("main", key) != meta("other", key))
      throw ReviewError(other_path + ": built with other rules or templates (meta " + key + " " +
                        (meta("other", key).empty() ? "(none)" : meta("other", key)) + ", this database has " +
                        (meta("main", key).empty() ? "(none)" : meta("main", key)) + "); nothing merged");
  Statement s(into, "SELECT o.sequence_id, o.digest = m.digest FROM other.stage_progress o JOIN main.stage_progress m "
                    "ON m.stage = o.stage AND m.sequence_id = o.sequence_id WHERE o.stage = 'keyframes' ORDER BY 1");
  int shared = 0;
  while (s.step()) {
    ++shared;
    if (s.integer(1) == 0)
      throw ReviewError(other_path + ": sequence " + s.text(0) +
                        " was built from other source data than this database's; nothing merged");
  }
  if (shared == 0) throw ReviewError(other_path + ": shares no built sequence with this database; nothing merged");
}

}  // namespace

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
  {
    Statement v(into, "PRAGMA other.user_version");
    v.step();
    if (v.integer(0) < 5)
      throw ReviewError(other_path + ": schema version " + std::to_string(v.integer(0)) +
                        " has no content hashes; open it once with this toolkit (it migrates) and merge again");
  }
  require_same_provenance(into, other_path);
  Transaction tx(into);
  // The copy's reviewers obey the rules of registering here: a name close to a registered one
  // is far more often a typo than a person, so its decisions stay out until it is registered.
  std::map<std::string, std::string> refused_names;  // name -> why
  {
    const auto known = reviewers(into);
    Statement s(into, "SELECT name, registered_at FROM other.reviewers WHERE name NOT IN (SELECT name FROM main.reviewers) "
                      "ORDER BY name");
    Statement ins(into, "INSERT INTO main.reviewers(name, registered_at) VALUES(?, ?)");
    while (s.step()) {
      const std::string name = s.text(0);
      if (!valid_reviewer_name(name)) {
        refused_names[name] = name_rule(name);
      } else if (const auto close = similar_reviewer(known, name)) {
        refused_names[name] = "reviewer '" + name + "' is close to the registered '" + *close +
                              "'; register them here (covlm review register " + name +
                              " --new-reviewer) if this is a different person, and merge again";
      } else {
        ResetGuard g(ins);
        ins.bind(1, name).bind(2, s.text(1)).run();
      }
    }
  }
  std::vector<PendingConflict> found;
  // item -> copy version number -> (this database's version number, the copy version's hash)
  std::map<std::string, std::map<int, std::pair<int, std::string>>> vmap;
  std::map<std::string, std::string> unmapped;  // "item#no" -> why its decisions stay out
  std::vector<std::string> item_ids;
  {
    Statement s(into, "SELECT DISTINCT o.item_id FROM other.item_versions o JOIN main.items i ON i.item_id = o.item_id "
                      "ORDER BY o.item_id");
    // (A version's own check results in the copy are not taken: the copy may say anything. The
    // caller runs the checks on every version this brings in; until then they are unchecked.)
    while (s.step()) item_ids.push_back(s.text(0));
  }
  for (const auto& item : item_ids) {
    auto mine = versions_of(into, "main", item);
    for (const auto& ov : versions_of(into, "other", item)) {
      const auto same = std::find_if(mine.begin(), mine.end(), [&](const VersionRow& m) {
        return m.sha256 == ov.sha256 && m.version_no == ov.version_no;
      });
      const auto same_text = same != mine.end() ? same : std::find_if(mine.begin(), mine.end(), [&](const VersionRow& m) {
        return m.sha256 == ov.sha256;
      });
      if (same_text != mine.end()) {
        vmap[item][ov.version_no] = {same_text->version_no, ov.sha256};
        continue;
      }
      if (ov.origin != "corrected" && ov.origin != "regenerated") {
        unmapped[item + "#" + std::to_string(ov.version_no)] =
            "its " + ov.origin + " text differs from this database's (drafted differently)";
        continue;
      }
      if (!ov.author.empty() && refused_names.count(ov.author)) {
        unmapped[item + "#" + std::to_string(ov.version_no)] = refused_names[ov.author];
        rep.refused.push_back(item + " version " + std::to_string(ov.version_no) + " in " + other_path + ": " +
                              refused_names[ov.author]);
        continue;
      }
      // The copy's correction (or regenerated draft) is new here: it gets the next free number.
      const int no = mine.empty() ? 1 : mine.back().version_no + 1;
      Statement ins(into,
                    "INSERT INTO main.item_versions(item_id, version_no, origin, content, draft_status, attempts, "
                    "drafter, model, server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, "
                    "author, note, created_at) SELECT item_id, ?, origin, content, 'unchecked', attempts, "
                    "drafter, model, server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, "
                    "author, note, created_at FROM other.item_versions WHERE version_id = ?");
      ins.bind(1, no).bind(2, ov.version_id).run();
      const int64_t new_id = into.last_insert_rowid();
      rep.to_check.emplace_back(item, no);
      ++rep.corrections_appended;
      const auto taken = std::find_if(mine.begin(), mine.end(), [&](const VersionRow& m) { return m.version_no == ov.version_no; });
      if (no != ov.version_no) ++rep.renumbered;
      if (taken != mine.end())
        found.push_back({item, no, ov.author, false, "correction",
                         "version " + std::to_string(ov.version_no) + " was corrected differently here (" +
                             taken->origin + (taken->author.empty() ? "" : " by " + taken->author) + ") and in " +
                             other_path + " (by " + ov.author + "), now version " + std::to_string(no) +
                             " here; judge the current version to resolve"});
      mine.push_back({new_id, no, ov.origin, ov.sha256, ov.author});
      vmap[item][ov.version_no] = {no, ov.sha256};
    }
  }

  std::vector<Decision> theirs;
  {
    Statement s(into, std::string("SELECT ") + kDecisionColumns + " FROM other.decisions ORDER BY decision_id");
    while (s.step()) theirs.push_back(read_decision(s));
  }
  for (auto& d : theirs) {
    const std::string what = "decision " + d.uid.substr(0, 12) + " (" + d.reviewer + ", " + d.verdict + ") on " +
                             d.item_id + " version " + std::to_string(d.version_no) + " in " + other_path;
    // First: an edited row must not hide behind the uid of the decision it was made from.
    if (decision_uid(d) != d.uid) {
      rep.refused.push_back(what + ": its uid is not its content's (edited in the copy)");
      continue;
    }
    if (uid_stored(into, d.uid)) {
      ++rep.already_present;
      continue;
    }
    const auto item = vmap.find(d.item_id);
    const auto v = item == vmap.end() ? decltype(item->second)::const_iterator() : item->second.find(d.version_no);
    if (item == vmap.end() || v == item->second.end()) {
      const auto why = unmapped.find(d.item_id + "#" + std::to_string(d.version_no));
      rep.refused.push_back(what + ": " + (why != unmapped.end() ? why->second : "not an item version of this database"));
      continue;
    }
    if (d.content_sha256 != v->second.second) {
      rep.refused.push_back(what + ": it judged text with SHA-256 " + (d.content_sha256.empty() ? "(none)" : d.content_sha256) +
                            ", not that version's");
      continue;
    }
    if (std::string why; canonical_utc(d.decided_at, &why) != d.decided_at) {
      rep.refused.push_back(what + ": decided_at '" + d.decided_at + "' is not a stored time (" +
                            (why.empty() ? "not in canonical form" : why) + ")");
      continue;
    }
    if (const auto bad = refused_names.find(d.reviewer); bad != refused_names.end()) {
      rep.refused.push_back(what + ": " + bad->second);
      continue;
    }
    const int no = v->second.first;
    if (d.audit && no != 1) {
      rep.refused.push_back(what + ": an audit decision, but that text is version " + std::to_string(no) + " here");
      continue;
    }
    if (d.audit && !is_in_audit_sample(into, d.item_id)) {
      rep.refused.push_back(what + ": an audit decision on an item in no audit sample of this database");
      continue;
    }
    if (d.audit && audit_decision_taken(into, d.item_id, d.reviewer)) {
      rep.refused.push_back(what + ": " + d.reviewer + " already gave an audit verdict on it here (one per auditor)");
      continue;
    }
    d.version_no = no;
    if (const std::string other = contradicting_verdict(into, d); !other.empty())
      found.push_back({d.item_id, no, d.reviewer, d.audit, "decision",
                       "reviewer " + d.reviewer + ": " + other + " here, " + d.verdict + " in " + other_path + "; " +
                           d.reviewer + " judges it again to resolve"});
    d.round = no;
    d.source = "merge";
    insert_decision(into, d);
    ++rep.appended;
  }
  {
    // The copy's undos come along for the decisions this database now has (matched by uid), each
    // held to the rules of a retraction (db/review_retractions.h).
    Statement has(into, "SELECT 1 FROM other.sqlite_master WHERE type = 'table' AND name = 'decision_retractions'");
    if (has.step()) {
      Statement s(into, "SELECT r.decision_uid, r.item_id, r.reviewer, r.retracted_at FROM other.decision_retractions r "
                        "WHERE r.decision_uid IN (SELECT uid FROM main.decisions) ORDER BY r.retraction_id");
      while (s.step()) {
        try {
          append_retraction(into, {s.text(0), s.text(1), s.text(2), s.text(3), "merge"});
        } catch (const ReviewError& e) {
          rep.refused.push_back(std::string(e.what()) + " in " + other_path);
        }
      }
    }
  }
  store_conflicts(into, found);
  tx.commit();
  rep.conflicts = unresolved_conflicts(into);
  return rep;
}

void checkout_copy(Connection& c, const std::string& out) {
  std::error_code ec;
  if (std::filesystem::exists(out, ec)) throw ReviewError(out + ": exists; choose a new file");
  // VACUUM INTO writes a consistent snapshot even while others write to the database; into a
  // temporary name first, so a killed checkout never leaves a file that opens as a database.
  const std::string tmp = out + ".partial-" + std::to_string(::getpid());
  std::filesystem::remove(tmp, ec);
  try {
    Statement s(c, "VACUUM INTO ?");
    s.bind(1, tmp).run();
    std::filesystem::rename(tmp, out);
  } catch (...) {
    std::filesystem::remove(tmp, ec);
    throw;
  }
}

}  // namespace covlm::db
