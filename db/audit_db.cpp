#include "db/audit_db.h"

#include <algorithm>
#include <cctype>
#include <set>

#include <nlohmann/json.hpp>

#include "builder/layers/layer.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "review/audit/audit_sample.h"

namespace covlm::db {
namespace {

using json = nlohmann::json;

// audit_items and audit_adjudications deliberately carry no foreign key to items: rebuilding a
// sequence's key frames cascades deletes through items, and the record of what was drawn (seed,
// digest, allocation, rank keys) must survive that so the audit can still be accounted for.
constexpr const char* kAuditSchema = R"sql(
CREATE TABLE IF NOT EXISTS audit_samples(
  sample_id INTEGER PRIMARY KEY,
  seed TEXT NOT NULL,
  n INTEGER NOT NULL,
  layers TEXT NOT NULL,
  strata_spec TEXT NOT NULL,
  pool_size INTEGER NOT NULL,
  pool_digest TEXT NOT NULL,
  created_at TEXT NOT NULL,
  UNIQUE(seed, n, layers, strata_spec, pool_digest));
CREATE TABLE IF NOT EXISTS audit_strata(
  sample_id INTEGER NOT NULL REFERENCES audit_samples(sample_id) ON DELETE CASCADE,
  stratum TEXT NOT NULL,
  size INTEGER NOT NULL,
  allocated INTEGER NOT NULL,
  PRIMARY KEY(sample_id, stratum));
CREATE TABLE IF NOT EXISTS audit_items(
  sample_id INTEGER NOT NULL REFERENCES audit_samples(sample_id) ON DELETE CASCADE,
  item_id TEXT NOT NULL,
  stratum TEXT NOT NULL,
  rank_hex TEXT NOT NULL,
  position INTEGER NOT NULL,
  PRIMARY KEY(sample_id, item_id));
CREATE INDEX IF NOT EXISTS audit_items_by_item ON audit_items(item_id);
CREATE TABLE IF NOT EXISTS audit_adjudications(
  adjudication_id INTEGER PRIMARY KEY,
  sample_id INTEGER NOT NULL REFERENCES audit_samples(sample_id) ON DELETE CASCADE,
  item_id TEXT NOT NULL,
  verdict TEXT NOT NULL CHECK(verdict IN ('pass', 'reject')),
  categories TEXT NOT NULL,
  note TEXT NOT NULL,
  adjudicator TEXT NOT NULL,
  decided_at TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS audit_adjudications_by_item ON audit_adjudications(sample_id, item_id, adjudication_id);
)sql";


std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string out;
  for (std::size_t i = 0; i < v.size(); ++i) out += (i ? sep : "") + v[i];
  return out;
}

// SQLite integers are signed 64-bit; a seed above 2^63 would come back negative, so it is
// stored as its decimal text.
std::uint64_t parse_seed(const std::string& s) { return std::stoull(s); }

std::vector<std::string> normalized_layers(std::vector<std::string> layers) {
  if (layers.empty()) throw AuditError("audit sample: no layers given (expected some of L2, L3, L4)");
  for (const auto& l : layers)
    if (!is_drafted_layer(l))
      throw AuditError("audit sample: unknown layer '" + l + "' (expected L2, L3 or L4)");
  // The pool does not depend on the order the layers were named in, so neither may the sample.
  std::sort(layers.begin(), layers.end());
  layers.erase(std::unique(layers.begin(), layers.end()), layers.end());
  return layers;
}

void check_strata_spec(const std::vector<std::string>& spec) {
  std::set<std::string> seen;
  for (const auto& col : spec) {
    if (std::find(kAuditStrataColumns.begin(), kAuditStrataColumns.end(), col) == kAuditStrataColumns.end())
      throw AuditError("audit sample: unknown strata column '" + col + "' (expected layer, group, split or template)");
    if (!seen.insert(col).second) throw AuditError("audit sample: strata column '" + col + "' named twice");
  }
}

struct PoolRow {
  std::string item_id, layer, template_id, split;
};

std::vector<PoolRow> frozen_pool(Connection& c, const std::vector<std::string>& layers) {
  Statement s(c,
              "SELECT i.item_id, i.layer, i.template_id, fr.split FROM items i "
              "JOIN frames fr ON fr.sample_id = i.sample_id "
              "WHERE EXISTS (SELECT 1 FROM item_versions v WHERE v.item_id = i.item_id AND v.version_no = 1) "
              "ORDER BY i.item_id");
  std::vector<PoolRow> out;
  while (s.step()) {
    PoolRow r{s.text(0), s.text(1), s.text(2), s.text(3)};
    if (std::binary_search(layers.begin(), layers.end(), r.layer)) out.push_back(std::move(r));
  }
  return out;
}

std::string non_l3_label(const std::string& layer) { return layer == "L2" ? "scene" : "rationale"; }

std::string stratum_of(const PoolRow& r, const std::vector<std::string>& spec,
                       const std::map<std::string, std::string>& group_of_template) {
  if (spec.empty()) return "all";
  std::vector<std::string> parts;
  for (const auto& col : spec) {
    if (col == "layer") {
      parts.push_back(r.layer);
    } else if (col == "split") {
      parts.push_back(r.split);
    } else if (col == "template") {
      parts.push_back(r.layer == "L3" ? r.template_id : non_l3_label(r.layer));
    } else {  // group
      if (r.layer != "L3") {
        parts.push_back(non_l3_label(r.layer));
        continue;
      }
      const auto it = group_of_template.find(r.template_id);
      if (it == group_of_template.end())
        throw AuditError("audit sample: item " + r.item_id + " has template '" + r.template_id +
                         "', which the CDQA catalog does not list");
      parts.push_back(it->second);
    }
  }
  return join(parts, "|");
}

AuditSample read_header(const Statement& s) {
  AuditSample a;
  a.sample_id = s.int64(0);
  a.seed = parse_seed(s.text(1));
  a.n = s.int64(2);
  a.layers = json::parse(s.text(3)).get<std::vector<std::string>>();
  a.strata_spec = json::parse(s.text(4)).get<std::vector<std::string>>();
  a.pool_size = s.int64(5);
  a.pool_digest = s.text(6);
  a.created_at = s.text(7);
  return a;
}

constexpr const char* kHeaderColumns = "sample_id, seed, n, layers, strata_spec, pool_size, pool_digest, created_at";

std::vector<std::string> resolve_categories(Connection& c, const std::vector<std::string>& raw) {
  std::vector<std::string> out;
  for (const auto& r : raw) {
    const std::string key = category_key(c, r);
    if (std::find(out.begin(), out.end(), key) == out.end()) out.push_back(key);
  }
  return out;
}

}  // namespace

const char* audit_schema() { return kAuditSchema; }

AuditSample draw_audit_sample(Connection& c, const AuditSampleOptions& o) {
  if (o.n < 1) throw AuditError("audit sample: n must be at least 1 (got " + std::to_string(o.n) + ")");
  const std::vector<std::string> layers = normalized_layers(o.layers);
  check_strata_spec(o.strata);

  std::map<std::string, std::string> group_of_template;
  const bool needs_groups = std::find(o.strata.begin(), o.strata.end(), "group") != o.strata.end() &&
                            std::binary_search(layers.begin(), layers.end(), std::string("L3"));
  if (needs_groups)
    for (const auto& t : load_templates(o.templates_dir.empty() ? templates_dir() : o.templates_dir).templates)
      group_of_template[t.id] = t.group;

  const std::string layers_json = json(layers).dump(), spec_json = json(o.strata).dump();
  // One write transaction from reading the pool to storing the sample: a second process drawing
  // the same sample waits, then finds this one instead of storing a copy.
  Transaction tx(c);
  const std::vector<PoolRow> rows = frozen_pool(c, layers);
  if (rows.empty())
    throw AuditError("audit sample: no items of " + join(layers, ", ") + " have a first drafted version yet");
  std::vector<audit::PoolItem> pool;
  pool.reserve(rows.size());
  for (const auto& r : rows) pool.push_back({r.item_id, stratum_of(r, o.strata, group_of_template)});
  const audit::SampleResult drawn = audit::draw_sample(pool, o.seed, o.n);

  std::optional<std::int64_t> existing;
  {
    Statement s(c, "SELECT sample_id FROM audit_samples WHERE seed = ? AND n = ? AND layers = ? AND strata_spec = ? "
                   "AND pool_digest = ?");
    s.bind(1, std::to_string(o.seed)).bind(2, o.n).bind(3, layers_json).bind(4, spec_json).bind(5, drawn.pool_digest);
    if (s.step()) existing = s.int64(0);
  }
  if (existing) {
    tx.commit();
    AuditSample a = *audit_sample(c, *existing);
    a.already_drawn = true;
    return a;
  }
  Statement ins(c, "INSERT INTO audit_samples(seed, n, layers, strata_spec, pool_size, pool_digest, created_at) "
                   "VALUES(?, ?, ?, ?, ?, ?, ?)");
  ins.bind(1, std::to_string(o.seed)).bind(2, o.n).bind(3, layers_json).bind(4, spec_json);
  ins.bind(5, drawn.pool_size).bind(6, drawn.pool_digest).bind(7, now_utc(c)).run();
  const std::int64_t id = c.last_insert_rowid();
  Statement st(c, "INSERT INTO audit_strata(sample_id, stratum, size, allocated) VALUES(?, ?, ?, ?)");
  for (const auto& h : drawn.strata) {
    ResetGuard g(st);
    st.bind(1, id).bind(2, h.key).bind(3, h.size).bind(4, h.allocated).run();
  }
  Statement it(c, "INSERT INTO audit_items(sample_id, item_id, stratum, rank_hex, position) VALUES(?, ?, ?, ?, ?)");
  for (std::size_t i = 0; i < drawn.selected.size(); ++i) {
    ResetGuard g(it);
    const auto& sel = drawn.selected[i];
    it.bind(1, id).bind(2, sel.item_id).bind(3, sel.stratum).bind(4, sel.rank_hex);
    it.bind(5, static_cast<std::int64_t>(i)).run();
  }
  tx.commit();
  return *audit_sample(c, id);
}

std::optional<AuditSample> audit_sample(Connection& c, std::int64_t sample_id) {
  Statement h(c, std::string("SELECT ") + kHeaderColumns + " FROM audit_samples WHERE sample_id = ?");
  h.bind(1, sample_id);
  if (!h.step()) return std::nullopt;
  AuditSample a = read_header(h);
  Statement s(c, "SELECT stratum, size, allocated FROM audit_strata WHERE sample_id = ? ORDER BY stratum");
  s.bind(1, sample_id);
  while (s.step()) a.strata.push_back({s.text(0), s.int64(1), s.int64(2)});
  Statement i(c, "SELECT item_id, stratum, rank_hex, position FROM audit_items WHERE sample_id = ? ORDER BY position");
  i.bind(1, sample_id);
  while (i.step()) a.items.push_back({i.text(0), i.text(1), i.text(2), i.int64(3)});
  return a;
}

std::optional<AuditSample> latest_audit_sample(Connection& c) {
  Statement s(c, "SELECT MAX(sample_id) FROM audit_samples");
  if (!s.step() || s.is_null(0)) return std::nullopt;
  return audit_sample(c, s.int64(0));
}

std::optional<AuditSample> first_audit_sample(Connection& c) {
  Statement s(c, "SELECT MIN(sample_id) FROM audit_samples");
  if (!s.step() || s.is_null(0)) return std::nullopt;
  return audit_sample(c, s.int64(0));
}

std::vector<AuditSample> audit_samples(Connection& c) {
  Statement s(c, std::string("SELECT ") + kHeaderColumns + " FROM audit_samples ORDER BY sample_id");
  std::vector<AuditSample> out;
  while (s.step()) out.push_back(read_header(s));
  return out;
}

AuditSample require_audit_sample(Connection& c, std::int64_t sample_id) {
  // The first sample, not the latest: drawing another must not change what an existing
  // command (a report, the audit window) works on; the later ones are named by --sample.
  auto a = sample_id == 0 ? first_audit_sample(c) : audit_sample(c, sample_id);
  if (!a)
    throw AuditError(sample_id == 0 ? std::string("no audit sample has been drawn yet (covlm audit sample)")
                                    : "no audit sample " + std::to_string(sample_id));
  return *a;
}

bool is_in_audit_sample(Connection& c, const std::string& item_id) {
  Statement s(c, "SELECT 1 FROM audit_items WHERE item_id = ? LIMIT 1");
  s.bind(1, item_id);
  return s.step();
}

bool is_in_audit_sample(Connection& c, std::int64_t sample_id, const std::string& item_id) {
  Statement s(c, "SELECT 1 FROM audit_items WHERE sample_id = ? AND item_id = ?");
  s.bind(1, sample_id).bind(2, item_id);
  return s.step();
}

std::vector<std::string> open_audit_samples(Connection& c) {
  Statement s(c, "SELECT a.sample_id, COUNT(*), SUM((SELECT COUNT(DISTINCT d.reviewer) FROM decisions d "
                 "WHERE d.item_id = a.item_id AND d.audit = 1 AND d.version_no = 1) >= 2) "
                 "FROM audit_items a GROUP BY a.sample_id ORDER BY a.sample_id");
  std::vector<std::string> out;
  while (s.step())
    if (s.int64(2) < s.int64(1))
      out.push_back("sample " + std::to_string(s.int64(0)) + ": " + std::to_string(s.int64(2)) + " of " +
                    std::to_string(s.int64(1)) + " items have both verdicts");
  return out;
}

void record_forced_audit_read(Connection& c, const std::string& command) {
  Transaction tx(c);
  nlohmann::json reads = nlohmann::json::array();
  {
    Statement s(c, "SELECT value FROM meta WHERE key = 'audit_forced_reads'");
    if (s.step()) reads = nlohmann::json::parse(s.text(0), nullptr, false);
    if (!reads.is_array()) reads = nlohmann::json::array();
  }
  reads.push_back({{"command", command}, {"at", now_utc(c)}});
  Statement u(c, "INSERT INTO meta(key, value) VALUES('audit_forced_reads', ?) "
                 "ON CONFLICT(key) DO UPDATE SET value = excluded.value");
  u.bind(1, reads.dump()).run();
  tx.commit();
}

AuditJudgements audit_judgements(Connection& c, const AuditSample& sample) {
  std::set<std::string> in_sample;
  for (const auto& it : sample.items) in_sample.insert(it.item_id);
  AuditJudgements out;
  std::set<std::string> reviewers;
  // decisions() returns them in append order, so the last one seen per reviewer is the latest,
  // the same reading item_statuses gives the main review.
  for (const auto& d : decisions(c, "", true)) {
    if (!in_sample.contains(d.item_id)) continue;
    if (d.version_no != 1) {
      ++out.other_version_decisions;
      continue;
    }
    out.by_item[d.item_id][d.reviewer] = {d.reviewer, d.verdict, d.categories, d.note, d.decided_at, d.decision_id};
    reviewers.insert(d.reviewer);
  }
  out.reviewers.assign(reviewers.begin(), reviewers.end());
  return out;
}

std::vector<std::string> audit_reviewer_pair(const AuditJudgements& j, const std::vector<std::string>& given) {
  if (!given.empty()) {
    if (given.size() != 2 || given[0] == given[1])
      throw AuditError("the audit needs exactly two distinct reviewers (got " + join(given, ", ") + ")");
    return given;
  }
  if (j.reviewers.size() != 2)
    throw AuditError("the audit needs exactly two reviewers, but " + std::to_string(j.reviewers.size()) +
                     " have audit decisions on this sample" +
                     (j.reviewers.empty() ? std::string() : " (" + join(j.reviewers, ", ") + ")") +
                     "; name the two to compare");
  return j.reviewers;
}

Adjudication adjudicate(Connection& c, const AdjudicationInput& in) {
  const AuditSample sample = require_audit_sample(c, in.sample_id);
  const std::string where = " in audit sample " + std::to_string(sample.sample_id);
  if (!is_in_audit_sample(c, sample.sample_id, in.item_id))
    throw AuditError("item '" + in.item_id + "' is not" + where);
  require_reviewer(c, in.adjudicator);
  const AuditJudgements j = audit_judgements(c, sample);
  // The adjudicator settles what two others saw differently; one of them cannot be the judge.
  {
    Statement s(c, "SELECT 1 FROM decisions WHERE item_id = ? AND reviewer = ? AND audit = 1 LIMIT 1");
    s.bind(1, in.item_id).bind(2, in.adjudicator);
    if (s.step())
      throw AuditError(in.adjudicator + " judged '" + in.item_id + "' in the audit and cannot adjudicate it; "
                       "a third reviewer adjudicates");
  }
  const auto pair = audit_reviewer_pair(j, in.reviewers);
  const auto item = j.by_item.find(in.item_id);
  for (const auto& r : pair)
    if (item == j.by_item.end() || !item->second.contains(r))
      throw AuditError("item '" + in.item_id + "'" + where + " has no audit verdict from " + r +
                       " yet; only disagreements are adjudicated");
  const std::string& v1 = item->second.at(pair[0]).verdict;
  const std::string& v2 = item->second.at(pair[1]).verdict;
  if (v1 == v2)
    throw AuditError("item '" + in.item_id + "'" + where + ": " + pair[0] + " and " + pair[1] + " agree (" + v1 +
                     "); only disagreements are adjudicated");

  Adjudication a;
  a.sample_id = sample.sample_id;
  a.item_id = in.item_id;
  a.verdict = verdict_name(in.verdict);
  a.categories = resolve_categories(c, in.categories);
  if (in.verdict == Verdict::Reject && a.categories.empty())
    throw ReviewError("a reject of '" + in.item_id + "' needs at least one issue category");
  if (in.verdict == Verdict::Pass && !a.categories.empty())
    throw ReviewError("a pass of '" + in.item_id + "' cannot carry issue categories");
  a.note = in.note;
  a.adjudicator = in.adjudicator;
  a.decided_at = in.decided_at.empty() ? now_utc(c) : in.decided_at;
  Statement s(c, "INSERT INTO audit_adjudications(sample_id, item_id, verdict, categories, note, adjudicator, "
                 "decided_at) VALUES(?, ?, ?, ?, ?, ?, ?)");
  s.bind(1, a.sample_id).bind(2, a.item_id).bind(3, a.verdict).bind(4, json(a.categories).dump());
  s.bind(5, a.note).bind(6, a.adjudicator).bind(7, a.decided_at).run();
  a.adjudication_id = c.last_insert_rowid();
  return a;
}

Adjudication adjudicate(Connection& c, std::int64_t sample_id, const std::string& item_id, Verdict verdict,
                        const std::vector<std::string>& categories, const std::string& note,
                        const std::string& adjudicator) {
  AdjudicationInput in;
  in.sample_id = sample_id;
  in.item_id = item_id;
  in.verdict = verdict;
  in.categories = categories;
  in.note = note;
  in.adjudicator = adjudicator;
  return adjudicate(c, in);
}

std::map<std::string, Adjudication> adjudications(Connection& c, std::int64_t sample_id) {
  Statement s(c, "SELECT adjudication_id, sample_id, item_id, verdict, categories, note, adjudicator, decided_at "
                 "FROM audit_adjudications WHERE sample_id = ? ORDER BY adjudication_id");
  s.bind(1, sample_id);
  std::map<std::string, Adjudication> out;
  while (s.step()) {
    Adjudication a{s.int64(0), s.int64(1), s.text(2), s.text(3),
                   json::parse(s.text(4)).get<std::vector<std::string>>(), s.text(5), s.text(6), s.text(7)};
    out[a.item_id] = std::move(a);  // later rows supersede
  }
  return out;
}

}  // namespace covlm::db
