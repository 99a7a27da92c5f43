#include "builder/checks/checks.h"

#include <algorithm>
#include <cctype>
#include <regex>
#include <set>

#include "builder/util/utf8.h"

namespace covlm::checks {
namespace {

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Clauses: split at sentence ends and semicolons, so one clause usually speaks of one thing.
std::vector<std::string> clauses(const std::string& text) {
  std::vector<std::string> out;
  std::string cur;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    const bool end = c == ';' || c == '\n' ||
                     ((c == '.' || c == '!' || c == '?') &&
                      (i + 1 == text.size() || std::isspace(static_cast<unsigned char>(text[i + 1]))));
    if (end) {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else {
      cur.push_back(c);
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

// `word` (which may hold spaces) occurs in `text` with no letter right before or after it.
// Hand-written rather than a std::regex per call: the checks run over every clause of every draft.
bool has_word(const std::string& text, const std::string& word) {
  auto is_letter = [](char c) { return std::isalpha(static_cast<unsigned char>(c)) != 0; };
  for (size_t pos = text.find(word); pos != std::string::npos; pos = text.find(word, pos + 1)) {
    const size_t end = pos + word.size();
    if ((pos == 0 || !is_letter(text[pos - 1])) && (end == text.size() || !is_letter(text[end]))) return true;
  }
  return false;
}

std::string snippet(const std::string& s) { return s.size() > 120 ? utf8_prefix(s, 117) + "..." : s; }

}  // namespace

std::string_view check_name(Check c) {
  switch (c) {
    case Check::Schema: return "schema";
    case Check::Direction: return "direction";
    case Check::ObjectSource: return "object_source";
    case Check::TargetSeparation: return "target_separation";
    case Check::FutureExclusion: return "future_exclusion";
    case Check::RuleAnswer: return "rule_answer";
    case Check::AnswerForm: return "answer_form";
    case Check::RecordConsistency: return "record_consistency";
  }
  return "schema";
}

std::vector<std::string> mentioned_ids(const std::string& text) {
  static const std::regex re(R"(\[([EI][0-9]+)\])");
  std::vector<std::string> out;
  for (auto it = std::sregex_iterator(text.begin(), text.end(), re); it != std::sregex_iterator(); ++it)
    out.push_back((*it)[1].str());
  return out;
}

std::vector<Failure> check_schema(const DraftText& d) {
  std::vector<Failure> out;
  for (const auto& f : d.required_fields) {
    auto it = d.fields.find(f);
    if (it == d.fields.end())
      out.push_back({Check::Schema, "missing field '" + f + "'"});
    else if (std::all_of(it->second.begin(), it->second.end(), [](char c) { return std::isspace(static_cast<unsigned char>(c)); }))
      out.push_back({Check::Schema, "empty field '" + f + "'"});
  }
  return out;
}

namespace {
void collect_long(const nlohmann::json& v, const std::string& path, size_t limit, std::vector<Failure>& out) {
  if (v.is_string()) {
    if (const size_t n = utf8_length(v.get_ref<const std::string&>()); n > limit)
      out.push_back({Check::Schema, "field '" + path + "': " + std::to_string(n) + " characters, the limit is " +
                                        std::to_string(limit) + " (rules limits.text_field_max_chars)"});
  } else if (v.is_object()) {
    for (const auto& [k, e] : v.items()) collect_long(e, path.empty() ? k : path + "." + k, limit, out);
  } else if (v.is_array()) {
    for (size_t i = 0; i < v.size(); ++i) collect_long(v[i], path + "[" + std::to_string(i) + "]", limit, out);
  }
}
}  // namespace

std::vector<Failure> check_lengths(const nlohmann::json& annotation, const FieldLimits& limits) {
  std::vector<Failure> out;
  collect_long(annotation, "", limits.text_field_max_chars, out);
  return out;
}

std::vector<Failure> check_direction(const DraftText& d, const ObjectTable& objects) {
  // Direction words and the bin parts they claim.
  static const std::vector<std::pair<std::string, std::string>> kWords = {
      {"left", "left"}, {"right", "right"}, {"ahead", "front"}, {"in front", "front"},
      {"behind", "rear"}, {"rear", "rear"}};
  std::vector<Failure> out;
  for (const auto& [field, text] : d.fields)
    for (const auto& clause : clauses(text)) {
      const auto ids = mentioned_ids(clause);
      const std::set<std::string> distinct(ids.begin(), ids.end());
      if (distinct.size() != 1) continue;
      auto obj = objects.find(*distinct.begin());
      if (obj == objects.end()) continue;  // the object-source check reports it
      const std::string bin = obj->second.position_bin;
      const std::string lc = lower(clause);
      // "left turn", "turning right" describe motion, not position.
      static const std::regex kTurning(
          "(turn(ing|s|ed)?|lane change) (to the )?(left|right)|(left|right)[- ]turn(ing|s)?");
      const std::string cleaned = std::regex_replace(lc, kTurning, " ");
      for (const auto& [word, part] : kWords) {
        if (!has_word(cleaned, word)) continue;
        const bool ok = bin.find(part) != std::string::npos;
        if (!ok)
          out.push_back({Check::Direction, field + ": '" + word + "' about [" + obj->first + "], which is " + bin +
                                               ": \"" + snippet(clause) + "\""});
      }
    }
  return out;
}

std::vector<Failure> check_object_source(const DraftText& d, const ObjectTable& objects) {
  std::vector<Failure> out;
  std::set<std::string> reported;
  for (const auto& [field, text] : d.fields)
    for (const auto& id : mentioned_ids(text)) {
      if (!reported.insert(field + id).second) continue;
      auto it = objects.find(id);
      if (it == objects.end()) {
        out.push_back({Check::ObjectSource, field + ": [" + id + "] is not an object of this frame"});
        continue;
      }
      const bool roadside = it->second.source == "infra_only";
      if ((id[0] == 'I') != roadside)
        out.push_back({Check::ObjectSource, field + ": [" + id + "] has source " + it->second.source});
    }
  return out;
}

std::vector<Failure> check_target_separation(const DraftText& d, const Rules& rules) {
  std::vector<Failure> out;
  for (const auto& [field, text] : d.fields)
    for (const auto& line : clauses(text)) {
      std::string t = line;
      t.erase(0, t.find_first_not_of(" \t*-#"));
      for (const auto& bad : rules.l4.forbidden_lines)
        if (t.rfind(bad, 0) == 0)
          out.push_back({Check::TargetSeparation, field + ": structured-target line \"" + snippet(t) + "\""});
    }
  return out;
}

std::vector<Failure> check_future_exclusion(const DraftText& d, const Rules& rules) {
  std::vector<Failure> out;
  static const std::regex coords(R"([\[(]\s*-?\d+(\.\d+)?\s*,\s*-?\d+(\.\d+)?\s*[\])]\s*,\s*[\[(]\s*-?\d+(\.\d+)?\s*,\s*-?\d+(\.\d+)?\s*[\])])");
  for (const auto& [field, text] : d.fields) {
    const std::string lc = lower(text);
    for (const auto& phrase : rules.l4.forbidden_phrases) {
      // Short all-caps tokens such as GT are matched as words, case-sensitively.
      const bool acronym = phrase.size() <= 3 && std::all_of(phrase.begin(), phrase.end(), [](char c) { return std::isupper(static_cast<unsigned char>(c)); });
      const bool hit = acronym ? has_word(text, phrase) : lc.find(lower(phrase)) != std::string::npos;
      if (hit) out.push_back({Check::FutureExclusion, field + ": mentions \"" + phrase + "\""});
    }
    if (std::regex_search(text, coords))
      out.push_back({Check::FutureExclusion, field + ": contains a serialized coordinate list"});
  }
  return out;
}

std::vector<Failure> run_checks(const DraftText& d, const ObjectTable& objects, const Rules& rules) {
  std::vector<Failure> out = check_schema(d);
  for (auto&& part : {check_direction(d, objects), check_object_source(d, objects),
                      check_target_separation(d, rules), check_future_exclusion(d, rules)})
    out.insert(out.end(), part.begin(), part.end());
  return out;
}

}  // namespace covlm::checks
