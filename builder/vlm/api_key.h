// The API key: read once from the environment variable the configuration names, and kept out of
// everything the client writes or returns (logs, errors, results). Only the request header
// carries it.
#pragma once

#include <string>
#include <string_view>

namespace covlm::vlm {

// The value of the environment variable `env_name`; "" when `env_name` is empty (no key, no
// Authorization header). Throws std::runtime_error naming the variable (never a value) when it
// is named but unset or empty: a misspelt name should stop the run, not send unauthenticated
// requests.
std::string read_api_key(const std::string& env_name);

// `text` with every occurrence of `secret` replaced by "<redacted>" (unchanged if secret is "").
// Applied to every string the client logs or returns, in case a server or proxy echoes headers.
std::string redact(std::string text, std::string_view secret);

}  // namespace covlm::vlm
