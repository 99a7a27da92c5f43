// Cutting text for a message without cutting a character: a prefix that ends before a UTF-8
// continuation byte, so the message stays valid UTF-8 (nlohmann::json refuses to serialize
// anything else, and a model's answer is often not ASCII).
#pragma once

#include <string>

namespace covlm {

inline std::string utf8_prefix(const std::string& s, size_t max_bytes) {
  if (s.size() <= max_bytes) return s;
  size_t n = max_bytes;
  while (n > 0 && (static_cast<unsigned char>(s[n]) & 0xC0) == 0x80) --n;
  return s.substr(0, n);
}

}  // namespace covlm
