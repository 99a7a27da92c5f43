#include "builder/vlm/api_key.h"

#include <cstdlib>
#include <stdexcept>

namespace covlm::vlm {

std::string read_api_key(const std::string& env_name) {
  if (env_name.empty()) return "";
  const char* value = std::getenv(env_name.c_str());
  if (value == nullptr || *value == '\0')
    throw std::runtime_error("vlm client: environment variable " + env_name +
                             " (the API key) is unset or empty");
  return value;
}

std::string redact(std::string text, std::string_view secret) {
  if (secret.empty()) return text;
  static constexpr std::string_view kMark = "<redacted>";
  for (size_t at = text.find(secret); at != std::string::npos;
       at = text.find(secret, at + kMark.size()))
    text.replace(at, secret.size(), kMark);
  return text;
}

}  // namespace covlm::vlm
