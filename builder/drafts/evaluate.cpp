#include "builder/drafts/evaluate.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <set>

#include "builder/drafts/answer_checks.h"
#include "builder/drafts/check_table.h"
#include "builder/util/json_strict.h"
#include "builder/util/utf8.h"

namespace covlm::drafts {
namespace {

using json = nlohmann::json;

// A model sometimes wraps its JSON in a Markdown fence despite the schema.
std::string strip_fence(const std::string& s) {
  const size_t open = s.find("```");
  if (open == std::string::npos) return s;
  const size_t body = s.find('\n', open);
  const size_t close = s.rfind("```");
  if (body == std::string::npos || close <= body) return s;
  return s.substr(body + 1, close - body - 1);
}

// "field 'answer' is a number, expected a string" for each present field of the wrong type.
std::vector<std::string> type_problems(const json& j, const std::vector<std::string>& fields) {
  std::vector<std::string> out;
  for (const auto& f : fields)
    if (j.is_object() && j.contains(f) && !j[f].is_string())
      out.push_back("field '" + f + "' is " +
                    (j[f].is_null() ? std::string("null")
                                    : std::string(j[f].is_array() || j[f].is_object() ? "an " : "a ") + j[f].type_name()) +
                    ", expected a string");
  return out;
}

// Parses the content and checks the schema's required string fields; the first failure says
// what was expected.
std::optional<json> parse_object(const std::string& content, const LayerPrompt& lp, std::vector<std::string>& problems) {
  json j;
  try {
    j = json::parse(strip_fence(content));
  } catch (const json::parse_error&) {
    const std::string head = utf8_prefix(content, 80);
    problems.push_back("the answer is not a JSON object (starts \"" + head + "\")");
    return std::nullopt;
  }
  if (!j.is_object()) {
    problems.push_back("the answer is JSON but not an object");
    return std::nullopt;
  }
  // A plain parse keeps the last of two values of one key; which one the model meant is unknown.
  if (const std::string dup = duplicate_json_key(strip_fence(content)); !dup.empty())
    problems.push_back("field '" + dup + "' is given twice");
  for (const auto& f : lp.required)
    if (!j.contains(f)) problems.push_back("missing field '" + f + "'");
  for (auto& p : type_problems(j, lp.required)) problems.push_back(std::move(p));
  const json& props = lp.schema.at("properties");
  for (const auto& [k, v] : j.items())
    if (!props.contains(k)) problems.push_back("unexpected field '" + k + "'");
  for (const auto& [k, v] : props.items())
    if (v.contains("enum") && j.contains(k) && j[k].is_string()) {
      const auto& allowed = v["enum"];
      if (std::find(allowed.begin(), allowed.end(), j[k]) == allowed.end())
        problems.push_back("field '" + k + "' is '" + j[k].get<std::string>() + "', expected one of " + allowed.dump());
    }
  return j;
}

checks::DraftText draft_text(const std::string& layer, const json& fields, const std::vector<std::string>& names) {
  checks::DraftText d;
  d.layer = layer;
  for (const auto& n : names) {
    // A field of the wrong type is reported as such (type_problems), not also as missing.
    if (fields.is_object() && fields.contains(n) && !fields[n].is_string()) continue;
    d.required_fields.push_back(n);
    if (fields.is_object() && fields.contains(n)) d.fields[n] = fields[n].get<std::string>();
  }
  return d;
}

void add_check(Evaluation& e, const std::string& name, const std::vector<std::string>& messages) {
  e.checks.push_back({name, messages.empty(), messages});
  for (const auto& m : messages) e.failures.push_back(name + ": " + m);
}

// Every check of the table that applies to this draft, in table order.
void run_table(Evaluation& e, const CheckInput& in) {
  for (const CheckRow& row : check_table()) {
    const CheckOutcome o = row.run(in);
    if (o.applies) add_check(e, std::string(checks::check_name(row.check)), o.failures);
  }
}

Evaluation unparsed(const std::vector<std::string>& problems) {
  Evaluation e;
  add_check(e, "schema", problems);
  return e;
}

std::set<std::string> ids_in(const std::string& s) {
  std::set<std::string> out;
  for (size_t i = 0; i < s.size(); ++i) {
    const char c = static_cast<char>(std::toupper(static_cast<unsigned char>(s[i])));
    if ((c != 'E' && c != 'I' && c != 'O') || (i > 0 && std::isalnum(static_cast<unsigned char>(s[i - 1])))) continue;
    size_t j = i + 1;
    while (j < s.size() && std::isdigit(static_cast<unsigned char>(s[j]))) ++j;
    if (j > i + 1 && (j == s.size() || !std::isalnum(static_cast<unsigned char>(s[j])))) out.insert(c + s.substr(i + 1, j - i - 1));
  }
  return out;
}

std::optional<double> number_in(const std::string& s) {
  for (size_t i = 0; i < s.size(); ++i)
    if (std::isdigit(static_cast<unsigned char>(s[i]))) {
      try {
        return std::stod(s.substr(i));
      } catch (...) {
        return std::nullopt;
      }
    }
  return std::nullopt;
}

Evaluation check_l3(const json& annotation, const FrameContext& ctx, const CdqaItem* item, const CdqaTemplate* tpl,
                    const TemplateSet* templates, const Rules& rules, std::vector<std::string> schema_problems) {
  Evaluation e;
  e.annotation = annotation;
  const checks::DraftText text = draft_text("L3", annotation, {"answer", "reason"});
  run_table(e, {"L3", e.annotation, text, ctx, rules, item, tpl, templates, std::move(schema_problems)});
  return e;
}

}  // namespace

std::string lower_alnum(const std::string& s) {
  std::string out;
  for (char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if (std::isalnum(u)) out.push_back(static_cast<char>(std::tolower(u)));
    else if (!out.empty() && out.back() != ' ') out.push_back(' ');
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

// A field's text; a field that is missing or not a string reads as "". Every reader of a stored
// answer goes through here (or checks the type first): a model's number or list where a string
// belongs is a check failure, never an exception.
std::string text_of(const json& j, const std::string& key) {
  if (!j.is_object()) return "";
  auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
}

bool is_na(const std::string& s) {
  const std::string l = lower_alnum(s);
  return l == "n a" || l == "na" || l == "none" || l.empty();
}


std::optional<size_t> option_index(const std::vector<std::string>& options, const std::string& answer) {
  const std::string d = lower_alnum(answer);
  // "B" or "B. Farther": an option letter stands for that option.
  if (!d.empty() && std::isalpha(static_cast<unsigned char>(d[0])) && (d.size() == 1 || d[1] == ' ')) {
    const auto k = static_cast<size_t>(d[0] - 'a');
    if (k < options.size() && (d.size() == 1 || d.substr(2) == lower_alnum(options[k]))) return k;
  }
  for (size_t k = 0; k < options.size(); ++k)
    if (d == lower_alnum(options[k])) return k;
  return std::nullopt;
}

bool answer_agrees(const CdqaTemplate& tpl, const std::string& drafted, const std::string& recomputed) {
  if (tpl.answer_form == "option") {
    if (const auto k = option_index(tpl.options, drafted)) return lower_alnum(tpl.options[*k]) == lower_alnum(recomputed);
    return lower_alnum(drafted) == lower_alnum(recomputed);
  }
  if (tpl.answer_form == "distance") {
    if (is_na(recomputed) || is_na(drafted)) return is_na(recomputed) == is_na(drafted);
    const auto a = number_in(drafted), b = number_in(recomputed);
    return a && b && std::abs(std::round(*a * 10) - std::round(*b * 10)) < 0.5;
  }
  if (tpl.answer_form == "token_and_factor") {
    const auto a = ids_in(drafted), b = ids_in(recomputed);
    if (b.empty()) return is_na(drafted);  // not any text without an id ("banana")
    return !a.empty() && *a.begin() == *b.begin() && a.size() == 1;
  }
  // Token lists: the drafted answer must be a list of ids at all ("banana" is not "[]").
  const auto a = id_list(drafted);
  return a && std::set<std::string>(a->begin(), a->end()) == ids_in(recomputed);
}

std::string l4_text(const json& l4, const Rules& rules) {
  static const char* kFields[] = {"scene_overview", "critical_objects_v2x", "decision_reasoning"};
  std::string s;
  for (size_t i = 0; i < 3; ++i) {
    const std::string heading = i < rules.l4.part_headings.size() ? rules.l4.part_headings[i] : "";
    s += (i ? "\n" : "") + heading + " " + text_of(l4, kFields[i]);
  }
  return s;
}

Evaluation evaluate_l2(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules) {
  std::vector<std::string> problems;
  const LayerPrompt& lp = p.layer("L2");
  auto j = parse_object(content, lp, problems);
  if (!j) return unparsed(problems);
  Evaluation e;
  e.annotation = json::object();
  for (const auto& f : lp.required) e.annotation[f] = j->value(f, json(""));
  const checks::DraftText text = draft_text("L2", *j, lp.required);
  run_table(e, {"L2", e.annotation, text, ctx, rules, nullptr, nullptr, nullptr, problems});
  return e;
}

Evaluation evaluate_l3(const std::string& content, const FrameContext& ctx, const CdqaItem& item,
                       const CdqaTemplate& tpl, const PromptSet& p, const Rules& rules, const TemplateSet* templates) {
  std::vector<std::string> problems;
  auto j = parse_object(content, p.layer("L3"), problems);
  if (!j) return unparsed(problems);
  json a = {{"template_id", item.template_id},
            {"question", item.question_released},
            {"answer_source", item.answer_source},
            {"answer", j->value("answer", json(""))},
            {"reason", j->value("reason", json(""))}};
  if (tpl.rule_computed()) {
    a["drafted_answer"] = a["answer"];
    a["answer"] = released_answer_text(ctx, item);
    a["rule_answer"] = item.rule_answer;
  }
  return check_l3(a, ctx, &item, &tpl, templates, rules, problems);
}

Evaluation evaluate_l4(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules) {
  std::vector<std::string> problems;
  const LayerPrompt& lp = p.layer("L4");
  auto j = parse_object(content, lp, problems);
  if (!j) return unparsed(problems);
  Evaluation e;
  e.annotation = json::object();
  for (const auto& f : lp.required) e.annotation[f] = j->value(f, json(""));
  const checks::DraftText text = draft_text("L4", *j, {"scene_overview", "critical_objects_v2x", "decision_reasoning"});
  run_table(e, {"L4", e.annotation, text, ctx, rules, nullptr, nullptr, nullptr, problems});
  return e;
}

Evaluation cut_off(int max_tokens) {
  const std::string limit = std::to_string(max_tokens);
  Evaluation e;
  e.checks.push_back({"schema", false, {"the answer was cut off at max_tokens (" + limit + ", finish_reason length); answer more briefly"}});
  e.failures.push_back("schema: " + e.checks.back().messages.front());
  return e;
}

Evaluation recheck(const std::string& layer, const json& annotation, const FrameContext& ctx, const CdqaItem* item,
                   const CdqaTemplate* tpl, const PromptSet& p, const Rules& rules, const TemplateSet* templates) {
  // An answer that did not parse is judged again from its text, so the checks stage says what
  // drafting said ("not a JSON object (starts ...)"), not something vaguer.
  if (annotation.is_object() && annotation.contains("unparsed_content")) {
    const std::string content = text_of(annotation, "unparsed_content");
    if (text_of(annotation, "finish_reason") == "length") {
      const json& n = annotation.contains("max_tokens") ? annotation["max_tokens"] : json();
      Evaluation e = cut_off(n.is_number_integer() ? n.get<int>() : 0);
      e.annotation = annotation;
      return e;
    }
    Evaluation e;
    if (layer == "L2") e = evaluate_l2(content, ctx, p, rules);
    else if (layer == "L4") e = evaluate_l4(content, ctx, p, rules);
    else if (item && tpl) e = evaluate_l3(content, ctx, *item, *tpl, p, rules, templates);
    else e = unparsed({"the answer did not parse"});
    e.annotation = annotation;
    return e;
  }
  Evaluation e;
  e.annotation = annotation;
  if (!annotation.is_object()) {
    add_check(e, "schema", {"the stored annotation is not a JSON object"});
    return e;
  }
  if (layer == "L2") {
    const auto& req = p.layer("L2").required;
    const checks::DraftText text = draft_text("L2", annotation, req);
    run_table(e, {"L2", e.annotation, text, ctx, rules, nullptr, nullptr, nullptr, type_problems(annotation, req)});
  } else if (layer == "L4") {
    const auto& req = p.layer("L4").required;
    std::vector<std::string> problems = type_problems(annotation, req);
    const auto& role = annotation.contains("trajectory_grounded_infra_role") ? annotation["trajectory_grounded_infra_role"] : json();
    const auto& allowed = p.layer("L4").schema["properties"]["trajectory_grounded_infra_role"]["enum"];
    if (role.is_string() && std::find(allowed.begin(), allowed.end(), role) == allowed.end())
      problems.push_back("field 'trajectory_grounded_infra_role' is '" + role.get<std::string>() + "', expected one of " +
                         allowed.dump());
    const checks::DraftText text =
        draft_text("L4", annotation, {"scene_overview", "critical_objects_v2x", "decision_reasoning"});
    run_table(e, {"L4", e.annotation, text, ctx, rules, nullptr, nullptr, nullptr, problems});
  } else {
    // The model's own answer of a rule-computed template is kept as drafted_answer; its type
    // problem is stated as drafting stated it, under the name the model was asked for.
    json asked = annotation;
    if (tpl && tpl->rule_computed() && annotation.contains("drafted_answer")) asked["answer"] = annotation["drafted_answer"];
    return check_l3(annotation, ctx, item, tpl, templates, rules, type_problems(asked, {"answer", "reason"}));
  }
  return e;
}

}  // namespace covlm::drafts

