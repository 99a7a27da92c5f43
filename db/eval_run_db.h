// The run database of `covlm eval run` (RUN/run.db, docs/evaluation.md): what one model answered
// on one release task, kept so that a killed run resumes without asking again. Three tables:
// run_meta (what the run is: task, release manifest hash, model, decoding; a resume must match),
// request_cache (the drafting stage's table: each raw answer under the hash of the exact
// request), and eval_answers ((sample, condition) -> the request key that answered it).
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "db/request_cache.h"
#include "db/sqlite.h"

namespace covlm::db {

// Opens (creating) the run database and its tables.
std::unique_ptr<Connection> open_eval_run_db(const std::filesystem::path& path);
// Read-only, for `covlm eval report`.
std::unique_ptr<Connection> open_eval_run_db_read_only(const std::filesystem::path& path);

std::map<std::string, std::string> eval_run_meta(Connection& c);
void set_eval_run_meta(Connection& c, const std::string& key, const std::string& value);

struct EvalAnswer {
  std::string sample_id, condition, request_key;
  std::string status;  // the cached response's: ok, truncated, http_error, ...
  std::string content;
  std::string server_model;
};

// Records that this request answered (sample, condition), replacing an earlier answer; runs in
// the caller's transaction, beside store_response.
void record_eval_answer(Connection& c, const std::string& sample_id, const std::string& condition,
                        const std::string& request_key);
// Every recorded answer with its cached response, in (sample, condition) order.
std::vector<EvalAnswer> eval_answers(Connection& c);

}  // namespace covlm::db
