#include "exports/public_index.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <initializer_list>
#include <optional>
#include <system_error>

namespace covlm::exports {
namespace {

using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

// One code point of UTF-8 text at `i` (a stray byte stands for itself).
struct CodePoint {
  uint32_t cp;
  size_t len;
};

CodePoint decode_at(std::string_view s, size_t i) {
  const auto b = static_cast<unsigned char>(s[i]);
  size_t len = b < 0x80 ? 1 : (b >> 5) == 0x6 ? 2 : (b >> 4) == 0xE ? 3 : (b >> 3) == 0x1E ? 4 : 0;
  if (len == 0 || i + len > s.size()) return {b, 1};
  uint32_t cp = len == 1 ? b : len == 2 ? (b & 0x1Fu) : len == 3 ? (b & 0x0Fu) : (b & 0x07u);
  for (size_t k = 1; k < len; ++k) {
    const auto c = static_cast<unsigned char>(s[i + k]);
    if ((c & 0xC0) != 0x80) return {b, 1};
    cp = (cp << 6) | (c & 0x3Fu);
  }
  return {cp, len};
}

// str.isspace(): Unicode White_Space plus the ASCII separators U+001C..U+001F.
bool is_py_space(uint32_t cp) {
  return (cp >= 0x09 && cp <= 0x0D) || (cp >= 0x1C && cp <= 0x20) || cp == 0x85 || cp == 0xA0 || cp == 0x1680 ||
         (cp >= 0x2000 && cp <= 0x200A) || cp == 0x2028 || cp == 0x2029 || cp == 0x202F || cp == 0x205F ||
         cp == 0x3000;
}

// The end of the run of Python whitespace starting at `i`, newlines included (a regex `\s*`).
size_t skip_space(std::string_view s, size_t i) {
  while (i < s.size()) {
    const CodePoint c = decode_at(s, i);
    if (!is_py_space(c.cp)) break;
    i += c.len;
  }
  return i;
}

char ascii_lower(char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c; }

// Whether `word` (lower-case ASCII) is at `i`, case-insensitively.
bool word_at(std::string_view s, size_t i, std::string_view word) {
  if (i + word.size() > s.size()) return false;
  for (size_t k = 0; k < word.size(); ++k)
    if (ascii_lower(s[i + k]) != word[k]) return false;
  return true;
}

bool is_digit(char c) { return c >= '0' && c <= '9'; }
// A regex word character, ASCII only: a non-ASCII letter after "Part 3" then reads as a word
// boundary, so a doubtful header is reported rather than missed.
bool is_word(char c) { return is_digit(c) || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; }

size_t line_end(std::string_view s, size_t i) {
  const size_t e = s.find('\n', i);
  return e == std::string_view::npos ? s.size() : e;
}

// `^\s*Part\s*(\d+)\b[^\n]*$` at line start `ls`: the number (leading zeros dropped) and the end.
struct AnyHeader {
  std::string number;
  size_t end = 0;
};
std::optional<AnyHeader> any_header_at(std::string_view s, size_t ls) {
  const size_t p = skip_space(s, ls);
  if (!word_at(s, p, "part")) return std::nullopt;
  const size_t q = skip_space(s, p + 4);
  size_t r = q;
  while (r < s.size() && is_digit(s[r])) ++r;
  if (r == q || (r < s.size() && is_word(s[r]))) return std::nullopt;
  std::string number(s.substr(q, r - q));
  number.erase(0, std::min(number.find_first_not_of('0'), number.size() - 1));
  return AnyHeader{number, line_end(s, r)};
}

// `^\s*Part\s*([1-3])\s*-\s*([^:\n]+?)\s*:\s*$` at line start `ls`.
struct ExactHeader {
  int part = 0;
  std::string label;  // as written
  size_t start = 0, end = 0;
};
std::optional<ExactHeader> exact_header_at(std::string_view s, size_t ls) {
  const size_t p = skip_space(s, ls);
  if (!word_at(s, p, "part")) return std::nullopt;
  const size_t q = skip_space(s, p + 4);
  if (q >= s.size() || s[q] < '1' || s[q] > '3') return std::nullopt;
  const size_t r = skip_space(s, q + 1);
  if (r >= s.size() || s[r] != '-') return std::nullopt;
  const size_t t = skip_space(s, r + 1);
  const size_t c = s.find_first_of(":\n", t);
  if (c == std::string_view::npos || s[c] != ':') return std::nullopt;
  std::string label(s.substr(t, c - t));
  label = python_strip(label);
  // An empty label still matches when the regex can give it one blank of the same line.
  if (label.empty() && !(t > r + 1 && s[t - 1] != '\n')) return std::nullopt;
  // After the colon only whitespace up to the end of the line (`\s*$`).
  const size_t e = line_end(s, c + 1);
  if (skip_space(s.substr(0, e), c + 1) != e) return std::nullopt;
  return ExactHeader{s[q] - '0', label, ls, c + 1};
}

// `^\s*WORD\s*:` anywhere (WORD lower-case; `plural_s` allows one trailing s).
bool field_line(std::string_view s, std::string_view word, bool plural_s) {
  for (size_t ls = 0; ls <= s.size();) {
    const size_t p = skip_space(s, ls);
    if (word_at(s, p, word)) {
      size_t q = p + word.size();
      if (plural_s && q < s.size() && ascii_lower(s[q]) == 's') {
        const size_t after = skip_space(s, q + 1);
        if (after < s.size() && s[after] == ':') return true;
      }
      q = skip_space(s, q);
      if (q < s.size() && s[q] == ':') return true;
    }
    const size_t nl = s.find('\n', ls);
    if (nl == std::string_view::npos) break;
    ls = nl + 1;
  }
  return false;
}

// _normalized_label(): lower-case, en dash as hyphen, whitespace runs as one space.
std::string normalized_label(std::string_view label) {
  std::string flat;
  for (size_t i = 0; i < label.size();) {
    const CodePoint c = decode_at(label, i);
    if (c.cp == 0x2013) flat += '-';
    else flat.append(label.substr(i, c.len));
    i += c.len;
  }
  std::string out;
  bool pending = false;
  for (size_t i = 0; i < flat.size();) {
    const CodePoint c = decode_at(flat, i);
    if (is_py_space(c.cp)) {
      pending = !out.empty();
    } else {
      if (pending) out += ' ';
      pending = false;
      for (size_t k = 0; k < c.len; ++k) out += ascii_lower(flat[i + k]);
    }
    i += c.len;
  }
  return out;
}

bool allowed_label(int part, const std::string& label) {
  static const std::vector<std::vector<std::string>> kAllowed = {
      {"scene overview", "scene understanding"},
      {"v2x-aware critical objects", "v2x aware critical objects", "v2x-aware critical evidence",
       "v2x aware critical evidence", "critical evidence", "critical objects visible from the ego view"},
      {"decision reasoning"}};
  for (const auto& a : kAllowed[static_cast<size_t>(part - 1)])
    if (a == label) return true;
  return false;
}

void append_string(std::string& out, std::string_view s) {
  out += '"';
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    switch (ch) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += ch;
        }
    }
  }
  out += '"';
}

void dump(std::string& out, const ojson& v) {
  switch (v.type()) {
    case ojson::value_t::object: {
      out += '{';
      bool first = true;
      for (const auto& [k, x] : v.items()) {
        if (!first) out += ", ";
        first = false;
        append_string(out, k);
        out += ": ";
        dump(out, x);
      }
      out += '}';
      return;
    }
    case ojson::value_t::array: {
      out += '[';
      for (size_t i = 0; i < v.size(); ++i) {
        if (i) out += ", ";
        dump(out, v[i]);
      }
      out += ']';
      return;
    }
    case ojson::value_t::string: append_string(out, v.get_ref<const std::string&>()); return;
    case ojson::value_t::boolean: out += v.get<bool>() ? "true" : "false"; return;
    case ojson::value_t::number_integer: out += std::to_string(v.get<int64_t>()); return;
    case ojson::value_t::number_unsigned: out += std::to_string(v.get<uint64_t>()); return;
    case ojson::value_t::number_float: out += python_float_repr(v.get<double>()); return;
    default: out += "null"; return;
  }
}

// str(value) of a JSON scalar as Python prints it.
std::string python_str(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "True" : "False";
  if (v.is_null()) return "None";
  if (v.is_number_float()) return python_float_repr(v.get<double>());
  return v.dump();
}

const json* field(const json& o, const char* key) {
  if (!o.is_object()) return nullptr;
  const auto it = o.find(key);
  return it == o.end() ? nullptr : &*it;
}

// first_non_empty(): the first value that is neither null nor "".
const json* first_non_empty(std::initializer_list<const json*> values) {
  for (const json* v : values)
    if (v && !v->is_null() && !(v->is_string() && v->get_ref<const std::string&>().empty())) return v;
  return nullptr;
}

ojson ordered(const json& v) { return ojson::parse(v.dump()); }

}  // namespace

std::string python_strip(std::string_view s) {
  size_t b = skip_space(s, 0), e = s.size();
  while (e > b) {
    size_t k = e - 1;
    while (k > b && (static_cast<unsigned char>(s[k]) & 0xC0) == 0x80) --k;
    const CodePoint c = decode_at(s, k);
    if (k + c.len != e || !is_py_space(c.cp)) break;
    e = k;
  }
  return std::string(s.substr(b, e - b));
}

std::string python_float_repr(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "Infinity" : "-Infinity";
  if (v == 0) return std::signbit(v) ? "-0.0" : "0.0";
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, std::fabs(v), std::chars_format::scientific);
  const std::string sci(buf, r.ptr);  // shortest round-trip digits: "d.ddde+XX"
  const size_t epos = sci.find('e');
  std::string digits = sci.substr(0, epos);
  if (digits.size() > 1) digits.erase(1, 1);  // drop the point
  const int exp10 = std::stoi(sci.substr(epos + 1));
  const int decpt = exp10 + 1;  // digits d1 d2 ... = 0.d1d2... * 10^decpt
  std::string out = v < 0 ? "-" : "";
  if (decpt <= -4 || decpt > 16) {
    out += digits.substr(0, 1);
    if (digits.size() > 1) out += "." + digits.substr(1);
    char e[16];
    std::snprintf(e, sizeof e, "e%c%02d", exp10 < 0 ? '-' : '+', std::abs(exp10));
    return out + e;
  }
  const auto n = static_cast<int>(digits.size());
  if (decpt <= 0) return out + "0." + std::string(static_cast<size_t>(-decpt), '0') + digits;
  if (decpt >= n) return out + digits + std::string(static_cast<size_t>(decpt - n), '0') + ".0";
  return out + digits.substr(0, static_cast<size_t>(decpt)) + "." + digits.substr(static_cast<size_t>(decpt));
}

std::string python_json_dumps(const ojson& v) {
  std::string out;
  dump(out, v);
  return out;
}

std::string python_path_join(std::string_view dir, std::string_view name) {
  std::string out = !dir.empty() && dir.front() == '/' ? "/" : "";
  for (size_t i = 0; i <= dir.size();) {
    size_t j = dir.find('/', i);
    if (j == std::string_view::npos) j = dir.size();
    const std::string_view part = dir.substr(i, j - i);
    if (!part.empty() && part != ".") {
      out += part;
      out += '/';
    }
    i = j + 1;
  }
  return out + std::string(name);
}

std::string public_target_text(std::string_view scene_overview, std::string_view critical_objects_v2x,
                               std::string_view decision_reasoning) {
  const std::string text = "Part 1 - Scene overview:\n" + python_strip(scene_overview) + "\n\n" +
                           "Part 2 - V2X-aware critical objects:\n" + python_strip(critical_objects_v2x) + "\n\n" +
                           "Part 3 - Decision reasoning:\n" + python_strip(decision_reasoning);
  return python_strip(text) + "\n";
}

std::vector<std::string> three_part_problems(std::string_view s) {
  std::vector<ExactHeader> exact;
  std::vector<AnyHeader> any;
  // finditer: matches do not overlap; each search resumes at the end of the previous match.
  for (size_t ls = 0, exact_from = 0, any_from = 0; ls <= s.size();) {
    if (ls >= exact_from)
      if (auto h = exact_header_at(s, ls)) {
        exact_from = h->end;
        exact.push_back(std::move(*h));
      }
    if (ls >= any_from)
      if (auto h = any_header_at(s, ls)) {
        any_from = h->end;
        any.push_back(std::move(*h));
      }
    const size_t nl = s.find('\n', ls);
    if (nl == std::string_view::npos) break;
    ls = nl + 1;
  }

  std::vector<std::string> errors;
  auto add = [&](const std::string& e) {
    if (std::find(errors.begin(), errors.end(), e) == errors.end()) errors.push_back(e);
  };
  if (!exact.empty() && !python_strip(s.substr(0, exact.front().start)).empty()) add("unexpected_preamble");
  const bool ordered_parts = exact.size() == 3 && exact[0].part == 1 && exact[1].part == 2 && exact[2].part == 3;
  if (!ordered_parts) add("expected_exactly_one_ordered_part_1_2_3_sequence");
  if (any.size() != 3 || any[0].number != "1" || any[1].number != "2" || any[2].number != "3")
    add("unexpected_or_duplicate_part_header");
  static const char* kSections[] = {"scene_understanding", "critical_evidence", "decision_reasoning"};
  bool nonempty[3] = {false, false, false};
  if (ordered_parts)
    for (size_t k = 0; k < 3; ++k) {
      if (!allowed_label(exact[k].part, normalized_label(exact[k].label)))
        add("unexpected_part_" + std::to_string(exact[k].part) + "_label");
      const size_t end = k + 1 < 3 ? exact[k + 1].start : s.size();
      nonempty[k] = !python_strip(s.substr(exact[k].end, end - exact[k].end)).empty();
    }
  for (size_t k = 0; k < 3; ++k)
    if (!nonempty[k]) add(std::string("empty_") + kSections[k]);
  if (std::any_of(any.begin(), any.end(), [](const AnyHeader& h) { return h.number == "4"; }))
    add("forbidden_part4_header");
  if (field_line(s, "action", false)) add("forbidden_action_field");
  if (field_line(s, "command", false)) add("forbidden_command_field");
  if (field_line(s, "waypoint", true)) add("forbidden_waypoint_field");
  return errors;
}

PublicIndexRow public_index_row(const std::string& sample_id, const json& l4, std::string_view l4_dir) {
  static const json kEmpty = json::object();
  PublicIndexRow out;
  const size_t u = sample_id.find('_');
  const json* split = first_non_empty({field(l4, "split")});
  const json* token = first_non_empty({field(l4, "token")});
  const json* images = field(l4, "images");
  const json* ego = first_non_empty({field(l4, "ego_image"), images ? field(*images, "ego") : nullptr});
  const json* infra = first_non_empty({field(l4, "infra_image"), images ? field(*images, "infra") : nullptr});
  const json* ga = field(l4, "gt_action");
  const json& gt_action = ga && ga->is_object() ? *ga : kEmpty;
  const json* cot_field = field(l4, "l4_cot");
  const json& cot = cot_field && cot_field->is_object() ? *cot_field : kEmpty;
  const json* act = field(cot, "action");
  const json& action = act && act->is_object() ? *act : kEmpty;
  const json* command = first_non_empty({field(gt_action, "command"), field(action, "command"), field(l4, "command")});
  const json* raw_waypoints =
      first_non_empty({field(gt_action, "waypoints"), field(action, "waypoints"), field(l4, "waypoints")});

  ojson waypoints = ojson::array();
  bool six = raw_waypoints && raw_waypoints->is_array() && raw_waypoints->size() == 6;
  for (size_t i = 0; six && i < 6; ++i) {
    const json& p = (*raw_waypoints)[i];
    six = p.is_array() && p.size() >= 2 && p[0].is_number() && p[1].is_number();
    if (six) waypoints.push_back(ojson::array({p[0].get<double>(), p[1].get<double>()}));
  }
  const std::string command_text = command ? python_str(*command) : "UNKNOWN";
  if (!ego) out.missing.push_back("ego_image");
  if (!infra) out.missing.push_back("infra_image");
  if (!six) out.missing.push_back("6-step waypoints");
  if (command_text == "UNKNOWN") out.missing.push_back("command");
  if (!out.missing.empty()) return out;

  auto text = [&](const char* key) {
    const json* v = first_non_empty({field(cot, key), field(l4, key)});
    return v ? python_str(*v) : std::string();
  };
  const json* bundle = field(l4, "input_bundle");
  const json* scene = first_non_empty({field(l4, "scene_token"), field(l4, "scene")});
  const json* l3 = first_non_empty({bundle ? field(*bundle, "l3_path") : nullptr, field(l4, "l3_path")});
  const json* horizon = first_non_empty({field(gt_action, "horizon_sec"), field(action, "horizon_sec")});
  const json* ids = field(l4, "critical_object_ids");
  const json* infra_ids = field(l4, "infra_only_critical_ids");

  ojson& r = out.row;
  r = ojson::object();
  r["sample_id"] = sample_id;
  r["token"] = token ? python_str(*token) : (u == std::string::npos ? sample_id : sample_id.substr(u + 1));
  r["split"] = split ? python_str(*split) : (u == std::string::npos ? std::string("train") : sample_id.substr(0, u));
  r["scene_token"] = scene ? ordered(*scene) : ojson();
  r["ego_image"] = python_str(*ego);
  r["infra_image"] = python_str(*infra);
  r["l4_path"] = python_path_join(l4_dir, sample_id + ".json");
  r["l3_path"] = l3 ? ordered(*l3) : ojson();
  r["target_text"] =
      public_target_text(text("scene_overview"), text("critical_objects_v2x"), text("decision_reasoning"));
  r["command"] = command_text;
  r["waypoints"] = std::move(waypoints);
  r["horizon_sec"] = horizon ? ordered(*horizon) : ojson(3.0);
  r["critical_object_ids"] = ids ? ordered(*ids) : ojson::array();
  r["infra_only_critical_ids"] = infra_ids ? ordered(*infra_ids) : ojson::array();
  return out;
}

}  // namespace covlm::exports
