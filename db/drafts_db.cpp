#include "db/drafts_db.h"

#include <stdexcept>

#include "builder/layers/layer.h"

#include <nlohmann/json.hpp>

namespace covlm::db {

const char* drafts_schema_v3() {
  return R"sql(
CREATE TABLE IF NOT EXISTS items(
  item_id TEXT PRIMARY KEY,
  layer TEXT NOT NULL,
  sample_id TEXT NOT NULL REFERENCES frames(sample_id) ON DELETE CASCADE,
  template_id TEXT NOT NULL,
  position INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS items_by_layer ON items(layer, sample_id, position);
CREATE TABLE IF NOT EXISTS item_versions(
  version_id INTEGER PRIMARY KEY,
  item_id TEXT NOT NULL REFERENCES items(item_id) ON DELETE CASCADE,
  version_no INTEGER NOT NULL,
  origin TEXT NOT NULL,
  content TEXT NOT NULL,
  draft_status TEXT NOT NULL,
  attempts INTEGER NOT NULL,
  drafter TEXT NOT NULL,
  model TEXT NOT NULL,
  server_model TEXT NOT NULL,
  params TEXT NOT NULL,
  prompt_sha256 TEXT NOT NULL,
  prompts_version TEXT NOT NULL,
  image_hashes TEXT NOT NULL,
  request_key TEXT NOT NULL,
  author TEXT NOT NULL,
  note TEXT NOT NULL,
  created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
  UNIQUE(item_id, version_no));
CREATE TABLE IF NOT EXISTS check_results(
  version_id INTEGER NOT NULL REFERENCES item_versions(version_id) ON DELETE CASCADE,
  check_name TEXT NOT NULL,
  passed INTEGER NOT NULL,
  messages TEXT NOT NULL,
  PRIMARY KEY(version_id, check_name));
CREATE TABLE IF NOT EXISTS draft_attempts(
  item_id TEXT NOT NULL REFERENCES items(item_id) ON DELETE CASCADE,
  attempt INTEGER NOT NULL,
  request_key TEXT NOT NULL,
  status TEXT NOT NULL,
  failures TEXT NOT NULL,
  PRIMARY KEY(item_id, attempt));
)sql";
}

std::string item_id_for(const std::string& sample_id, const std::string& layer, const std::string& template_id) {
  const auto l = parse_layer(layer);
  if (!l) throw std::invalid_argument("item id for '" + sample_id + "': unknown layer '" + layer + "' (expected L2, L3 or L4)");
  return format_item_id(sample_id, *l, template_id);
}

void upsert_items(Connection& c, const std::vector<Item>& items) {
  Statement s(c, "INSERT OR IGNORE INTO items(item_id, layer, sample_id, template_id, position) VALUES(?,?,?,?,?)");
  for (const auto& it : items) {
    ResetGuard g(s);
    s.bind(1, it.item_id).bind(2, it.layer).bind(3, it.sample_id).bind(4, it.template_id).bind(5, it.position).run();
  }
}

std::vector<Item> items(Connection& c, const std::string& layer, const std::string& sample_id) {
  Statement s(c,
              "SELECT item_id, layer, sample_id, template_id, position FROM items "
              "WHERE (?1 = '' OR layer = ?1) AND (?2 = '' OR sample_id = ?2) ORDER BY sample_id, layer, position");
  s.bind(1, layer).bind(2, sample_id);
  std::vector<Item> out;
  while (s.step()) out.push_back({s.text(0), s.text(1), s.text(2), s.text(3), s.integer(4)});
  return out;
}

std::vector<std::string> undrafted_item_ids(Connection& c, const std::string& layer) {
  Statement s(c,
              "SELECT i.item_id FROM items i WHERE i.layer = ? AND NOT EXISTS "
              "(SELECT 1 FROM item_versions v WHERE v.item_id = i.item_id) ORDER BY i.sample_id, i.position");
  s.bind(1, layer);
  std::vector<std::string> out;
  while (s.step()) out.push_back(s.text(0));
  return out;
}

namespace {

void insert_checks(Connection& c, int64_t version_id, const std::vector<CheckRecord>& checks) {
  Statement s(c, "INSERT INTO check_results(version_id, check_name, passed, messages) VALUES(?,?,?,?)");
  for (const auto& k : checks) {
    ResetGuard g(s);
    s.bind(1, version_id).bind(2, k.check).bind(3, k.passed ? 1 : 0).bind(4, nlohmann::json(k.messages).dump()).run();
  }
}

constexpr const char* kVersionColumns =
    "v.version_id, v.item_id, v.version_no, v.origin, v.content, v.draft_status, v.attempts, v.drafter, v.model, "
    "v.server_model, v.params, v.prompt_sha256, v.prompts_version, v.image_hashes, v.request_key, v.author, v.note";

ItemVersion read_version(const Statement& s) {
  ItemVersion v;
  v.version_id = s.int64(0);
  v.item_id = s.text(1);
  v.version_no = s.integer(2);
  v.origin = s.text(3);
  v.content_json = s.text(4);
  v.draft_status = s.text(5);
  v.attempts = s.integer(6);
  v.drafter = s.text(7);
  v.model = s.text(8);
  v.server_model = s.text(9);
  v.params_json = s.text(10);
  v.prompt_sha256 = s.text(11);
  v.prompts_version = s.text(12);
  v.image_hashes_json = s.text(13);
  v.request_key = s.text(14);
  v.author = s.text(15);
  v.note = s.text(16);
  return v;
}

std::vector<CheckRecord> read_checks(Connection& c, int64_t version_id) {
  Statement s(c, "SELECT check_name, passed, messages FROM check_results WHERE version_id = ? ORDER BY rowid");
  s.bind(1, version_id);
  std::vector<CheckRecord> out;
  while (s.step())
    out.push_back({s.text(0), s.integer(1) != 0, nlohmann::json::parse(s.text(2)).get<std::vector<std::string>>()});
  return out;
}

}  // namespace

std::optional<int64_t> insert_version(Connection& c, const ItemVersion& v) {
  Statement s(c,
              "INSERT OR IGNORE INTO item_versions(item_id, version_no, origin, content, draft_status, attempts, "
              "drafter, model, server_model, params, prompt_sha256, prompts_version, image_hashes, request_key, "
              "author, note) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
  s.bind(1, v.item_id).bind(2, v.version_no).bind(3, v.origin).bind(4, v.content_json).bind(5, v.draft_status);
  s.bind(6, v.attempts).bind(7, v.drafter).bind(8, v.model).bind(9, v.server_model).bind(10, v.params_json);
  s.bind(11, v.prompt_sha256).bind(12, v.prompts_version).bind(13, v.image_hashes_json).bind(14, v.request_key);
  s.bind(15, v.author).bind(16, v.note).run();
  if (sqlite3_changes(c.handle()) == 0) return std::nullopt;
  const int64_t id = c.last_insert_rowid();
  insert_checks(c, id, v.checks);
  return id;
}

std::optional<ItemVersion> current_version(Connection& c, const std::string& item_id) {
  Statement s(c, std::string("SELECT ") + kVersionColumns +
                     " FROM item_versions v WHERE v.item_id = ? ORDER BY v.version_no DESC LIMIT 1");
  s.bind(1, item_id);
  if (!s.step()) return std::nullopt;
  ItemVersion v = read_version(s);
  v.checks = read_checks(c, v.version_id);
  return v;
}

std::optional<ItemVersion> item_version(Connection& c, const std::string& item_id, int version_no) {
  Statement s(c, std::string("SELECT ") + kVersionColumns + " FROM item_versions v WHERE v.item_id = ? AND v.version_no = ?");
  s.bind(1, item_id).bind(2, version_no);
  if (!s.step()) return std::nullopt;
  ItemVersion v = read_version(s);
  v.checks = read_checks(c, v.version_id);
  return v;
}

std::vector<ItemVersion> current_versions(Connection& c, const std::string& layer) {
  Statement s(c, std::string("SELECT ") + kVersionColumns +
                     " FROM item_versions v JOIN items i ON i.item_id = v.item_id "
                     "WHERE (?1 = '' OR i.layer = ?1) AND v.version_no = "
                     "(SELECT MAX(version_no) FROM item_versions w WHERE w.item_id = v.item_id) "
                     "ORDER BY i.sample_id, i.layer, i.position");
  s.bind(1, layer);
  std::vector<ItemVersion> out;
  std::map<int64_t, size_t> index;
  while (s.step()) {
    index[s.int64(0)] = out.size();
    out.push_back(read_version(s));
  }
  Statement k(c,
              "SELECT r.version_id, r.check_name, r.passed, r.messages FROM check_results r "
              "JOIN item_versions v ON v.version_id = r.version_id JOIN items i ON i.item_id = v.item_id "
              "WHERE (?1 = '' OR i.layer = ?1) ORDER BY r.rowid");
  k.bind(1, layer);
  while (k.step())
    if (auto it = index.find(k.int64(0)); it != index.end())
      out[it->second].checks.push_back(
          {k.text(1), k.integer(2) != 0, nlohmann::json::parse(k.text(3)).get<std::vector<std::string>>()});
  return out;
}

void replace_checks(Connection& c, int64_t version_id, const std::vector<CheckRecord>& checks,
                    const std::string& draft_status) {
  Statement d(c, "DELETE FROM check_results WHERE version_id = ?");
  d.bind(1, version_id).run();
  insert_checks(c, version_id, checks);
  Statement u(c, "UPDATE item_versions SET draft_status = ? WHERE version_id = ?");
  u.bind(1, draft_status).bind(2, version_id).run();
}

void record_attempt(Connection& c, const DraftAttempt& a) {
  Statement s(c, "INSERT OR REPLACE INTO draft_attempts(item_id, attempt, request_key, status, failures) VALUES(?,?,?,?,?)");
  s.bind(1, a.item_id).bind(2, a.attempt).bind(3, a.request_key).bind(4, a.status).bind(5, a.failures_json).run();
}

std::vector<DraftAttempt> attempts(Connection& c, const std::string& item_id) {
  Statement s(c, "SELECT item_id, attempt, request_key, status, failures FROM draft_attempts WHERE item_id = ? ORDER BY attempt");
  s.bind(1, item_id);
  std::vector<DraftAttempt> out;
  while (s.step()) out.push_back({s.text(0), s.integer(1), s.text(2), s.text(3), s.text(4)});
  return out;
}

}  // namespace covlm::db
