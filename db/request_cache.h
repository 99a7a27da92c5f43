// The drafting request cache: the hash of (model, sampling parameters, prompt text,
// image hashes) -> the raw response with its status, timing and the server-reported model. A
// rerun never asks again for a cached request unless told to refresh.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "db/sqlite.h"

namespace covlm::db {

// The table, in the work database (schema version 2) and in an evaluation run database.
inline constexpr const char* kRequestCacheSchema = R"sql(
CREATE TABLE IF NOT EXISTS request_cache(
  request_key TEXT PRIMARY KEY,
  model TEXT NOT NULL,
  server_model TEXT NOT NULL,
  params TEXT NOT NULL,
  prompt_sha256 TEXT NOT NULL,
  image_hashes TEXT NOT NULL,
  status TEXT NOT NULL,
  http_code INTEGER NOT NULL,
  content TEXT NOT NULL,
  raw_response TEXT NOT NULL,
  attempts INTEGER NOT NULL,
  elapsed_s REAL NOT NULL,
  prompt_tokens INTEGER NOT NULL,
  completion_tokens INTEGER NOT NULL);
)sql";

struct CachedResponse {
  std::string request_key;
  std::string model;            // asked for
  std::string server_model;     // what answered
  std::string params_json;      // sampling parameters as sent (canonical JSON)
  std::string prompt_sha256;    // of the exact request body
  std::string image_hashes_json;
  std::string status;           // ok, truncated, http_error, transport_error, bad_response
  int64_t http_code = 0;
  std::string content;
  std::string raw_response;
  int attempts = 0;
  double elapsed_s = 0;
  int64_t prompt_tokens = -1, completion_tokens = -1;
};

// Canonical key: SHA-256 over a JSON array [model, params, prompt text, image hashes] with
// sorted keys, so the same request always maps to the same row.
std::string request_key(const std::string& model, const nlohmann::json& params,
                        const std::string& prompt_text, const std::vector<std::string>& image_sha256);

std::optional<CachedResponse> lookup_response(Connection& c, const std::string& request_key);
// Replaces an earlier row for the key (a --refresh, or a failed attempt being retried).
void store_response(Connection& c, const CachedResponse& r);
int64_t cached_response_count(Connection& c, const std::string& status = "");

}  // namespace covlm::db
