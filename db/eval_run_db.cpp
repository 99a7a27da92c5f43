#include "db/eval_run_db.h"

namespace covlm::db {
namespace {

constexpr const char* kEvalRunSchema = R"sql(
CREATE TABLE IF NOT EXISTS run_meta(
  key TEXT PRIMARY KEY,
  value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS eval_answers(
  sample_id TEXT NOT NULL,
  condition TEXT NOT NULL,
  request_key TEXT NOT NULL,
  PRIMARY KEY(sample_id, condition));
)sql";

}  // namespace

std::unique_ptr<Connection> open_eval_run_db(const std::filesystem::path& path) {
  // NORMAL under WAL keeps every commit across a killed process without an fsync per answer.
  auto c = std::make_unique<Connection>(path, /*create=*/true, Durability::Normal);
  c->exec(kRequestCacheSchema);
  c->exec(kEvalRunSchema);
  return c;
}

std::unique_ptr<Connection> open_eval_run_db_read_only(const std::filesystem::path& path) {
  return std::make_unique<Connection>(path, Connection::ReadOnly{});
}

std::map<std::string, std::string> eval_run_meta(Connection& c) {
  std::map<std::string, std::string> out;
  Statement s(c, "SELECT key, value FROM run_meta");
  while (s.step()) out[s.text(0)] = s.text(1);
  return out;
}

void set_eval_run_meta(Connection& c, const std::string& key, const std::string& value) {
  Statement s(c, "INSERT OR REPLACE INTO run_meta(key, value) VALUES(?, ?)");
  s.bind(1, key).bind(2, value).run();
}

void record_eval_answer(Connection& c, const std::string& sample_id, const std::string& condition,
                        const std::string& request_key) {
  Statement s(c, "INSERT OR REPLACE INTO eval_answers(sample_id, condition, request_key) VALUES(?, ?, ?)");
  s.bind(1, sample_id).bind(2, condition).bind(3, request_key).run();
}

std::vector<EvalAnswer> eval_answers(Connection& c) {
  std::vector<EvalAnswer> out;
  Statement s(c, "SELECT a.sample_id, a.condition, a.request_key, r.status, r.content, r.server_model "
                 "FROM eval_answers a JOIN request_cache r ON r.request_key = a.request_key "
                 "ORDER BY a.sample_id, a.condition");
  while (s.step()) out.push_back({s.text(0), s.text(1), s.text(2), s.text(3), s.text(4), s.text(5)});
  return out;
}

}  // namespace covlm::db
