#include "db/request_cache.h"

#include "builder/util/sha256.h"

namespace covlm::db {

std::string request_key(const std::string& model, const nlohmann::json& params,
                        const std::string& prompt_text, const std::vector<std::string>& image_sha256) {
  // nlohmann::json keeps object keys sorted, so dump() is canonical for the same content.
  const nlohmann::json key = nlohmann::json::array({model, params, prompt_text, image_sha256});
  return sha256_hex(key.dump());
}

std::optional<CachedResponse> lookup_response(Connection& c, const std::string& key) {
  Statement s(c, "SELECT model, server_model, params, prompt_sha256, image_hashes, status, http_code, content, "
                 "raw_response, attempts, elapsed_s, prompt_tokens, completion_tokens FROM request_cache "
                 "WHERE request_key = ?");
  s.bind(1, key);
  if (!s.step()) return std::nullopt;
  CachedResponse r;
  r.request_key = key;
  r.model = s.text(0);
  r.server_model = s.text(1);
  r.params_json = s.text(2);
  r.prompt_sha256 = s.text(3);
  r.image_hashes_json = s.text(4);
  r.status = s.text(5);
  r.http_code = s.int64(6);
  r.content = s.text(7);
  r.raw_response = s.text(8);
  r.attempts = s.integer(9);
  r.elapsed_s = s.real(10);
  r.prompt_tokens = s.int64(11);
  r.completion_tokens = s.int64(12);
  return r;
}

void store_response(Connection& c, const CachedResponse& r) {
  Statement s(c, "INSERT OR REPLACE INTO request_cache(request_key, model, server_model, params, prompt_sha256, "
                 "image_hashes, status, http_code, content, raw_response, attempts, elapsed_s, prompt_tokens, "
                 "completion_tokens) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
  s.bind(1, r.request_key).bind(2, r.model).bind(3, r.server_model).bind(4, r.params_json)
      .bind(5, r.prompt_sha256).bind(6, r.image_hashes_json).bind(7, r.status).bind(8, r.http_code)
      .bind(9, r.content).bind(10, r.raw_response).bind(11, r.attempts).bind(12, r.elapsed_s)
      .bind(13, r.prompt_tokens).bind(14, r.completion_tokens).run();
}

int64_t cached_response_count(Connection& c, const std::string& status) {
  Statement s(c, status.empty() ? "SELECT COUNT(*) FROM request_cache"
                                : "SELECT COUNT(*) FROM request_cache WHERE status = ?");
  if (!status.empty()) s.bind(1, status);
  s.step();
  return s.int64(0);
}

}  // namespace covlm::db
