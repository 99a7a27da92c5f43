#include "builder/spd/validate.h"

#include <charconv>
#include <cmath>
#include <cstdio>

namespace covlm::spd {
namespace {

// The value as a JSON-ish quoted string with anything outside printable ASCII escaped, cut at
// 40 characters so a megabyte of junk does not become a megabyte of message.
std::string quoted(std::string_view s) {
  std::string out = "\"";
  size_t n = 0;
  for (const char ch : s) {
    if (++n > 40) {
      out += "...";
      break;
    }
    const auto c = static_cast<unsigned char>(ch);
    if (c >= 0x20 && c < 0x7f && c != '"' && c != '\\') {
      out += ch;
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    }
  }
  out += "\"";
  if (s.size() > 40) out += " (" + std::to_string(s.size()) + " bytes)";
  return out;
}

bool ascii_digits(std::string_view s) {
  for (const char c : s)
    if (c < '0' || c > '9') return false;
  return !s.empty();
}

std::string fixed_digits(std::string_view s, size_t n, const char* what, const char* example) {
  if (s.size() == n && ascii_digits(s)) return {};
  return std::string("expected a ") + what + " of exactly " + std::to_string(n) + " ASCII digits (such as \"" +
         example + "\"), found " + quoted(s);
}

std::string format_number(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 6);
  return std::string(buf, r.ptr);
}

}  // namespace

std::string frame_id_problem(std::string_view s) { return fixed_digits(s, 6, "frame id", "000009"); }

std::string sequence_id_problem(std::string_view s) { return fixed_digits(s, 4, "sequence id", "0000"); }

std::string track_id_problem(std::string_view s, bool minus_one_allowed) {
  if (minus_one_allowed && s == "-1") return {};
  if (ascii_digits(s) && s.size() <= 18) return {};
  return std::string("expected a track id of 1 to 18 ASCII digits") + (minus_one_allowed ? " or \"-1\"" : "") +
         ", found " + quoted(s);
}

std::string token_problem(std::string_view s) {
  bool ok = !s.empty() && s.size() <= 128;
  for (const char c : s)
    ok = ok && ((c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '-' ||
                c == '_' || c == '.');
  if (ok) return {};
  return "expected a token of 1 to 128 characters from A-Z a-z 0-9 . _ -, found " + quoted(s);
}

std::string escape_control(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else {
      out += ch;
    }
  }
  return out;
}

std::string range_problem(double v, const Range& r) {
  if (std::isfinite(v) && v >= r.lo && v <= r.hi) return {};
  std::string unit = *r.unit ? std::string(" ") + r.unit : std::string();
  return "expected a number in [" + format_number(r.lo) + ", " + format_number(r.hi) + "]" + unit + ", found " +
         format_number(v);
}

}  // namespace covlm::spd
