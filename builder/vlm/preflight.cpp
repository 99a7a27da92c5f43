#include "builder/vlm/preflight.h"

#include <curl/curl.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "builder/vlm/api_key.h"
#include "builder/vlm/chat_reply.h"
#include "builder/vlm/curl_transfer.h"
#include "builder/vlm/endpoints.h"
#include "covlm/version.h"

namespace covlm::vlm {
namespace {

using json = nlohmann::json;

size_t append(char* data, size_t size, size_t n, void* out) {
  static_cast<std::string*>(out)->append(data, size * n);
  return size * n;
}

struct Easy {
  CURL* h = curl_easy_init();
  curl_slist* headers = nullptr;
  ~Easy() {
    curl_slist_free_all(headers);
    if (h) curl_easy_cleanup(h);
  }
};

const char* kSkipHint = " (a server without GET /v1/models: --skip-preflight)";

}  // namespace

std::string models_url(const std::string& base_url) {
  std::string url = chat_completions_url(base_url);
  url.resize(url.size() - std::string("/chat/completions").size());
  return url + "/models";
}

std::vector<std::string> list_models(const std::string& base_url, const ClientConfig& config) {
  const std::string where = "GET " + without_credentials(models_url(base_url));
  const std::string key = read_api_key(config.api_key_env);
  Easy e;
  if (!e.h) throw std::runtime_error("vlm preflight: curl_easy_init failed");
  std::string body;
  char error[CURL_ERROR_SIZE] = {};
  e.headers = curl_slist_append(e.headers, ("User-Agent: " + (config.user_agent.empty() ? std::string("covlm/") + kToolkitVersion
                                                                                          : config.user_agent)).c_str());
  if (!key.empty()) e.headers = curl_slist_append(e.headers, ("Authorization: Bearer " + key).c_str());
  const std::string url = models_url(base_url);
  const long connect_ms = std::max(1L, static_cast<long>(std::llround(config.connect_timeout_s * 1000)));
  const long total_ms = std::max(1L, static_cast<long>(std::llround(std::min(config.total_timeout_s, 30.0) * 1000)));
  curl_easy_setopt(e.h, CURLOPT_URL, url.c_str());
  curl_easy_setopt(e.h, CURLOPT_PROTOCOLS_STR, "http,https");
  curl_easy_setopt(e.h, CURLOPT_HTTPHEADER, e.headers);
  curl_easy_setopt(e.h, CURLOPT_WRITEFUNCTION, &append);
  curl_easy_setopt(e.h, CURLOPT_WRITEDATA, &body);
  curl_easy_setopt(e.h, CURLOPT_ERRORBUFFER, error);
  curl_easy_setopt(e.h, CURLOPT_CONNECTTIMEOUT_MS, connect_ms);
  curl_easy_setopt(e.h, CURLOPT_TIMEOUT_MS, total_ms);
  curl_easy_setopt(e.h, CURLOPT_NOSIGNAL, 1L);
  if (!config.use_proxy_from_env) curl_easy_setopt(e.h, CURLOPT_PROXY, "");
  const CURLcode code = curl_easy_perform(e.h);
  if (code != CURLE_OK)
    throw std::runtime_error("vlm preflight: " + where + ": no answer: " + redact(describe_curl_failure(code, error), key) +
                             " (is the server running at this --vlm-url?)");
  const long status = http_status_of(e.h);
  if (status == 401 || status == 403)
    throw std::runtime_error("vlm preflight: " + where + ": HTTP " + std::to_string(status) + ": " +
                             redact(parse_error_message(body), key) + " (check the API key variable " +
                             (config.api_key_env.empty() ? std::string("--api-key-env: none is set") : config.api_key_env) + ")");
  if (status < 200 || status >= 300)
    throw std::runtime_error("vlm preflight: " + where + ": HTTP " + std::to_string(status) + ": " +
                             redact(parse_error_message(body), key) + kSkipHint);
  const json j = json::parse(body, nullptr, false);
  if (!j.is_object() || !j.contains("data") || !j["data"].is_array())
    throw std::runtime_error("vlm preflight: " + where + ": not a model list (expected {\"data\": [{\"id\": ...}]})" + kSkipHint);
  std::vector<std::string> ids;
  for (const auto& m : j["data"])
    if (m.is_object() && m.contains("id") && m["id"].is_string()) ids.push_back(m["id"].get<std::string>());
  return ids;
}

void preflight(const ClientConfig& config) {
  read_api_key(config.api_key_env);  // a named variable that is unset is an error before anything is sent
  for (const auto& base : config.base_urls) {
    const auto ids = list_models(base, config);
    if (std::find(ids.begin(), ids.end(), config.model) != ids.end()) continue;
    std::string served;
    for (const auto& id : ids) served += (served.empty() ? "" : ", ") + id;
    throw std::runtime_error("vlm preflight: " + without_credentials(base) + " does not serve model '" + config.model +
                             "' (it serves: " + (served.empty() ? std::string("none") : served) + "); check --model");
  }
}

}  // namespace covlm::vlm
