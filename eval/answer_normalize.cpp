#include "eval/answer_normalize.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

namespace covlm::eval {
namespace {

using json = nlohmann::json;

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v'; }
bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_alpha(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }
char to_lower(char c) { return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c; }
char to_upper(char c) { return (c >= 'a' && c <= 'z') ? static_cast<char>(c - 'a' + 'A') : c; }

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

// Quotes a model may wrap a whole answer in ("\"B\"", "'Farther'", "`N/A`").
std::string_view strip_quotes(std::string_view s) {
  while (s.size() >= 2 && (s.front() == '"' || s.front() == '\'' || s.front() == '`') &&
         s.back() == s.front()) {
    s = trim(s.substr(1, s.size() - 2));
  }
  return s;
}

// A one-element list holding a string is how some models answer a single choice (["B"]).
const json* unwrap_single(const json& v) {
  if (v.is_array() && v.size() == 1 && v[0].is_string()) return &v[0];
  return &v;
}

bool is_na_word(const std::string& folded) {
  return folded == "n/a" || folded == "na" || folded == "none" || folded == "n.a" ||
         folded == "not applicable";
}

// Parses [i, j) of `text` if it is one JSON value; discarded on failure (never throws).
json parse_quiet(std::string_view text) {
  return json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
}

// Index of the '}' closing the '{' at `open`, skipping braces inside JSON strings; npos if none.
size_t matching_brace(std::string_view t, size_t open) {
  int depth = 0;
  bool in_string = false;
  for (size_t i = open; i < t.size(); ++i) {
    const char c = t[i];
    if (in_string) {
      if (c == '\\') ++i;
      else if (c == '"') in_string = false;
      continue;
    }
    if (c == '"') in_string = true;
    else if (c == '{') ++depth;
    else if (c == '}' && --depth == 0) return i;
  }
  return std::string_view::npos;
}

}  // namespace

std::string describe(const InputProblem& p) {
  std::string s = p.file;
  if (p.line > 0) s += ":" + std::to_string(p.line);
  s += ": ";
  if (!p.field.empty()) s += "field '" + p.field + "': ";
  s += "expected " + p.expected;
  return s;
}

namespace {
std::string join_problems(const std::vector<InputProblem>& problems) {
  constexpr size_t kShown = 20;  // the full list is in InputError::problems
  std::string s;
  for (size_t i = 0; i < problems.size() && i < kShown; ++i) {
    if (i) s += '\n';
    s += describe(problems[i]);
  }
  if (problems.size() > kShown)
    s += "\n... and " + std::to_string(problems.size() - kShown) + " more problems";
  return s;
}
}  // namespace

InputError::InputError(std::vector<InputProblem> p)
    : std::runtime_error(join_problems(p)), problems(std::move(p)) {}

std::vector<JsonlRow> parse_jsonl(std::string_view text, const std::string& file,
                                  std::vector<InputProblem>& problems) {
  std::vector<JsonlRow> rows;
  if (text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);  // UTF-8 BOM from some editors
  int line = 0;
  size_t pos = 0;
  while (pos <= text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view l = text.substr(pos, end - pos);
    ++line;
    pos = end + 1;
    if (trim(l).empty()) {
      if (end == text.size()) break;
      continue;
    }
    json v = parse_quiet(l);
    if (v.is_discarded()) {
      problems.push_back({file, line, "", "a JSON object (the line is not valid JSON)"});
    } else if (!v.is_object()) {
      problems.push_back({file, line, "", std::string("a JSON object, found ") + v.type_name()});
    } else {
      rows.push_back({line, std::move(v)});
    }
    if (end == text.size()) break;
  }
  return rows;
}

std::string read_text_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError({{path.string(), 0, "", "a readable file"}});
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string normalize_key(std::string_view k) {
  std::string out;
  for (char c : trim(k)) out += (c == ' ' || c == '-') ? '_' : to_lower(c);
  while (!out.empty() && out.front() == '_') out.erase(out.begin());
  while (!out.empty() && out.back() == '_') out.pop_back();
  return out;
}

std::optional<std::string> normalize_condition(std::string_view condition) {
  std::string c = normalize_key(condition);
  if (c == kPublicValidCondition) return std::string(kConditions[0]);
  for (auto k : kConditions)
    if (c == k) return c;
  return std::nullopt;
}

std::string fold_text(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  bool pending_space = false;
  for (char c : s) {
    if (is_space(c)) {
      pending_space = !out.empty();
      continue;
    }
    if (pending_space) out += ' ';
    pending_space = false;
    out += to_lower(c);
  }
  while (!out.empty() && (out.back() == '.' || out.back() == ' ')) out.pop_back();
  return out;
}

std::optional<json> extract_json_object(std::string_view text,
                                        const std::function<bool(const json&)>& wanted) {
  // Fences first: a fenced block is what the model meant as its answer.
  for (size_t open = text.find("```"); open != std::string_view::npos;) {
    const size_t body = text.find('\n', open + 3);  // skip the info string ("json")
    if (body == std::string_view::npos) break;
    const size_t close = text.find("```", body + 1);
    if (close == std::string_view::npos) break;
    json v = parse_quiet(text.substr(body + 1, close - body - 1));
    if (!v.is_discarded() && v.is_object() && wanted(v)) return v;
    open = text.find("```", close + 3);
  }
  for (size_t i = text.find('{'); i != std::string_view::npos; i = text.find('{', i + 1)) {
    const size_t j = matching_brace(text, i);
    if (j == std::string_view::npos) continue;
    json v = parse_quiet(text.substr(i, j - i + 1));
    if (!v.is_discarded() && v.is_object() && wanted(v)) return v;
  }
  return std::nullopt;
}

std::vector<ParsedOption> parse_options(const std::vector<std::string>& options) {
  std::vector<ParsedOption> out;
  out.reserve(options.size());
  for (const auto& raw : options) {
    std::string_view s = trim(raw);
    ParsedOption o;
    if (s.size() >= 3 && s[0] == '(' && is_alpha(s[1]) && s[2] == ')') {
      o.letter = to_upper(s[1]);
      s.remove_prefix(3);
    } else if (s.size() >= 2 && is_alpha(s[0]) && (s[1] == '.' || s[1] == ')' || s[1] == ':') &&
               (s.size() == 2 || is_space(s[2]))) {
      o.letter = to_upper(s[0]);
      s.remove_prefix(2);
    }
    o.text_folded = fold_text(s);
    out.push_back(std::move(o));
  }
  return out;
}

std::optional<std::string> normalize_option_answer(const json& answer_in,
                                                   const std::vector<ParsedOption>& options) {
  const json& answer = *unwrap_single(answer_in);
  if (!answer.is_string()) return std::nullopt;
  const std::string f = fold_text(strip_quotes(trim(answer.get_ref<const std::string&>())));
  if (f.empty()) return std::nullopt;
  if (options.empty()) return f;
  for (const auto& o : options)
    if (f == o.text_folded) return o.text_folded;

  // Letter forms: "b", "(b)", "b)", "b:", and the same followed by the option's text.
  char letter = 0;
  std::string_view rest;
  std::string_view v = f;
  if (v.size() >= 3 && v[0] == '(' && is_alpha(v[1]) && v[2] == ')') {
    letter = to_upper(v[1]);
    rest = v.substr(3);
  } else if (v.size() == 1 && is_alpha(v[0])) {
    letter = to_upper(v[0]);
  } else if (v.size() >= 2 && is_alpha(v[0]) && (v[1] == '.' || v[1] == ')' || v[1] == ':') &&
             (v.size() == 2 || v[2] == ' ')) {
    letter = to_upper(v[0]);
    rest = v.substr(2);
  }
  if (letter == 0) return std::nullopt;
  const std::string rest_folded = fold_text(rest);
  for (const auto& o : options) {
    if (o.letter != letter) continue;
    if (rest_folded.empty() || rest_folded == o.text_folded) return o.text_folded;
    return std::nullopt;  // the letter and the text name different options
  }
  return std::nullopt;
}

namespace {

bool is_token_trim_char(char c) {
  return is_space(c) || c == '[' || c == ']' || c == '(' || c == ')' || c == '<' || c == '>' ||
         c == '"' || c == '\'' || c == '`' || c == '.';
}

// Splits "O3, O5" / "[O3]; [O5]" / "O3 and O5" into upper-cased tokens.
void split_tokens(std::string_view s, std::vector<std::string>& out) {
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ',' || s[i] == ';' || is_space(s[i]))) ++i;
    size_t j = i;
    while (j < s.size() && s[j] != ',' && s[j] != ';' && !is_space(s[j])) ++j;
    std::string_view t = s.substr(i, j - i);
    while (!t.empty() && is_token_trim_char(t.front())) t.remove_prefix(1);
    while (!t.empty() && is_token_trim_char(t.back())) t.remove_suffix(1);
    if (!t.empty()) {
      std::string u;
      for (char c : t) u += to_upper(c);
      if (u != "AND") out.push_back(std::move(u));
    }
    i = j;
  }
}

std::optional<std::string> token_key(const json& list) {
  std::vector<std::string> tokens;
  for (const auto& e : list) {
    if (e.is_string()) split_tokens(e.get_ref<const std::string&>(), tokens);
    else if (e.is_number_integer()) tokens.push_back(std::to_string(e.get<int64_t>()));
    else return std::nullopt;
  }
  std::sort(tokens.begin(), tokens.end());
  tokens.erase(std::unique(tokens.begin(), tokens.end()), tokens.end());
  if (tokens.size() == 1 && (tokens[0] == "NONE" || tokens[0] == "N/A")) tokens.clear();
  std::string key = "[";
  for (size_t i = 0; i < tokens.size(); ++i) {
    if (i) key += ',';
    key += tokens[i];
  }
  return key + "]";
}

}  // namespace

std::optional<std::string> normalize_token_list(const json& answer) {
  if (answer.is_array()) return token_key(answer);
  if (!answer.is_string()) return std::nullopt;
  const std::string_view s = strip_quotes(trim(answer.get_ref<const std::string&>()));
  const std::string f = fold_text(s);
  if (f.empty()) return std::nullopt;
  if (is_na_word(f) || f == "[]") return std::string("[]");
  if (s.front() == '[') {
    json v = parse_quiet(s);
    if (!v.is_discarded() && v.is_array()) return token_key(v);
  }
  return token_key(json::array({std::string(s)}));
}

std::optional<int64_t> decimal_to_tenths(std::string_view s) {
  bool negative = false;
  size_t i = 0;
  if (i < s.size() && (s[i] == '+' || s[i] == '-')) negative = s[i++] == '-';
  std::string digits;  // all mantissa digits, decimal point removed
  long point = 0;      // digits before the decimal point
  bool any = false;
  for (; i < s.size() && is_digit(s[i]); ++i, any = true) digits += s[i];
  point = static_cast<long>(digits.size());
  if (i < s.size() && s[i] == '.') {
    for (++i; i < s.size() && is_digit(s[i]); ++i, any = true) digits += s[i];
  }
  if (!any) return std::nullopt;
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    bool eneg = false;
    if (i < s.size() && (s[i] == '+' || s[i] == '-')) eneg = s[i++] == '-';
    long e = 0;
    size_t n = 0;
    for (; i < s.size() && is_digit(s[i]); ++i, ++n) {
      if (n >= 6) return std::nullopt;
      e = e * 10 + (s[i] - '0');
    }
    if (n == 0) return std::nullopt;
    point += eneg ? -e : e;
  }
  if (i != s.size()) return std::nullopt;
  // Leading zeros carry no value; dropping them keeps the overflow test honest.
  size_t lead = 0;
  while (lead < digits.size() && digits[lead] == '0') ++lead;
  digits.erase(0, lead);
  point -= static_cast<long>(lead);
  // The value is 0.d1d2d3... x 10^point; tenths are the first point+1 digits, the next decides.
  const long keep = point + 1;
  if (keep > 17) return std::nullopt;
  int64_t tenths = 0;
  for (long k = 0; k < keep; ++k)
    tenths = tenths * 10 + (k < static_cast<long>(digits.size()) ? digits[k] - '0' : 0);
  const int next = (keep >= 0 && keep < static_cast<long>(digits.size())) ? digits[keep] - '0' : 0;
  if (next >= 5) ++tenths;  // half away from zero: the magnitude rounds up, the sign follows
  return negative ? -tenths : tenths;
}

std::string format_tenths_m(int64_t tenths) {
  const bool negative = tenths < 0;
  const int64_t a = negative ? -tenths : tenths;
  return (negative ? "-" : "") + std::to_string(a / 10) + "." + std::to_string(a % 10) + " m";
}

std::optional<std::string> normalize_distance(const json& answer_in) {
  const json& answer = *unwrap_single(answer_in);
  std::optional<int64_t> tenths;
  if (answer.is_number_integer()) {
    const int64_t v = answer.is_number_unsigned()
                          ? static_cast<int64_t>(std::min<uint64_t>(answer.get<uint64_t>(), 1ULL << 62))
                          : answer.get<int64_t>();
    if (v > 100'000'000'000'000LL || v < -100'000'000'000'000LL) return std::nullopt;
    tenths = v * 10;
  } else if (answer.is_number_float()) {
    const double d = answer.get<double>();
    if (!std::isfinite(d)) return std::nullopt;
    std::array<char, 64> buf{};
    const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), d);  // shortest round trip
    tenths = decimal_to_tenths(std::string_view(buf.data(), static_cast<size_t>(r.ptr - buf.data())));
  } else if (answer.is_string()) {
    const std::string& s = answer.get_ref<const std::string&>();
    const std::string f = fold_text(strip_quotes(trim(s)));
    if (is_na_word(f)) return std::string("N/A");
    // Find every number not glued to a preceding letter/digit (so "O3" is not 3).
    std::vector<std::string_view> numbers;
    size_t unit_from = 0;
    for (size_t i = 0; i < s.size();) {
      const char c = s[i];
      const bool starts = is_digit(c) ||
                          ((c == '+' || c == '-') && i + 1 < s.size() &&
                           (is_digit(s[i + 1]) || (s[i + 1] == '.' && i + 2 < s.size() && is_digit(s[i + 2])))) ||
                          (c == '.' && i + 1 < s.size() && is_digit(s[i + 1]));
      const bool glued = i > 0 && (is_alpha(s[i - 1]) || is_digit(s[i - 1]) || s[i - 1] == '_' || s[i - 1] == '.');
      if (!starts || glued) {
        ++i;
        continue;
      }
      size_t j = i;
      if (s[j] == '+' || s[j] == '-') ++j;
      while (j < s.size() && is_digit(s[j])) ++j;
      if (j < s.size() && s[j] == '.') {
        ++j;
        while (j < s.size() && is_digit(s[j])) ++j;
      }
      if (j < s.size() && (s[j] == 'e' || s[j] == 'E')) {
        size_t k = j + 1;
        if (k < s.size() && (s[k] == '+' || s[k] == '-')) ++k;
        if (k < s.size() && is_digit(s[k])) {
          while (k < s.size() && is_digit(s[k])) ++k;
          j = k;
        }
      }
      numbers.push_back(std::string_view(s).substr(i, j - i));
      unit_from = j;
      i = j;
    }
    if (numbers.size() != 1) return std::nullopt;
    size_t u = unit_from;
    while (u < s.size() && is_space(s[u])) ++u;
    std::string unit;
    while (u < s.size() && is_alpha(s[u])) unit += to_lower(s[u++]);
    if (!unit.empty() && unit != "m" && unit != "meter" && unit != "meters" && unit != "metre" &&
        unit != "metres")
      return std::nullopt;
    tenths = decimal_to_tenths(numbers[0]);
  }
  if (!tenths) return std::nullopt;
  return format_tenths_m(*tenths);
}

double round_fixed(double v, int decimals) {
  if (!std::isfinite(v)) return v;
  const double scale = std::pow(10.0, decimals);
  const double r = std::round(v * scale) / scale;
  return r == 0.0 ? 0.0 : r;
}

}  // namespace covlm::eval
