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

// Characters (code points) of valid UTF-8; each byte that is not a continuation byte counts one.
inline size_t utf8_length(const std::string& s) {
  size_t n = 0;
  for (const char c : s) n += (static_cast<unsigned char>(c) & 0xC0) != 0x80;
  return n;
}

// The offset of the first byte that is not part of valid UTF-8 (overlong forms, surrogates and
// code points above U+10FFFF included), or npos when all of `s` is valid.
inline size_t utf8_invalid_at(const std::string& s) {
  size_t i = 0;
  while (i < s.size()) {
    const auto b = static_cast<unsigned char>(s[i]);
    size_t n = 0;
    unsigned cp = 0;
    if (b < 0x80) {
      ++i;
      continue;
    }
    if (b >= 0xC2 && b <= 0xDF) n = 1, cp = b & 0x1Fu;
    else if (b >= 0xE0 && b <= 0xEF) n = 2, cp = b & 0x0Fu;
    else if (b >= 0xF0 && b <= 0xF4) n = 3, cp = b & 0x07u;
    else return i;
    for (size_t k = 1; k <= n; ++k) {
      if (i + k >= s.size()) return i;
      const auto c = static_cast<unsigned char>(s[i + k]);
      if ((c & 0xC0) != 0x80) return i;
      cp = (cp << 6) | (c & 0x3Fu);
    }
    if ((n == 2 && (cp < 0x800 || (cp >= 0xD800 && cp <= 0xDFFF))) || (n == 3 && (cp < 0x10000 || cp > 0x10FFFF)))
      return i;
    i += n + 1;
  }
  return std::string::npos;
}

}  // namespace covlm
