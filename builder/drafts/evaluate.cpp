#include "builder/drafts/evaluate.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <set>

namespace covlm::drafts {
namespace {

using json = nlohmann::json;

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

// A model sometimes wraps its JSON in a Markdown fence despite the schema.
std::string strip_fence(const std::string& s) {
  const size_t open = s.find("```");
  if (open == std::string::npos) return s;
  const size_t body = s.find('\n', open);
  const size_t close = s.rfind("```");
  if (body == std::string::npos || close <= body) return s;
  return s.substr(body + 1, close - body - 1);
}

// Parses the content and checks the schema's required string fields; the first failure says
// what was expected.
std::optional<json> parse_object(const std::string& content, const LayerPrompt& lp, std::vector<std::string>& problems) {
  json j;
  try {
    j = json::parse(strip_fence(content));
  } catch (const json::parse_error&) {
    const std::string head = content.substr(0, 80);
    problems.push_back("the answer is not a JSON object (starts \"" + head + "\")");
    return std::nullopt;
  }
  if (!j.is_object()) {
    problems.push_back("the answer is JSON but not an object");
    return std::nullopt;
  }
  for (const auto& f : lp.required) {
    if (!j.contains(f)) problems.push_back("missing field '" + f + "'");
    else if (!j[f].is_string()) problems.push_back("field '" + f + "' is not a string");
  }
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
    d.required_fields.push_back(n);
    if (fields.contains(n) && fields[n].is_string()) d.fields[n] = fields[n].get<std::string>();
  }
  return d;
}

void add_check(Evaluation& e, const std::string& name, const std::vector<std::string>& messages) {
  e.checks.push_back({name, messages.empty(), messages});
  for (const auto& m : messages) e.failures.push_back(name + ": " + m);
}

// The five checks over the text fields; a schema failure reported before them.
void run_five(Evaluation& e, const checks::DraftText& d, const FrameContext& ctx, const Rules& rules,
              std::vector<std::string> schema_problems) {
  for (const auto& f : checks::check_schema(d)) schema_problems.push_back(f.message);
  add_check(e, "schema", schema_problems);
  std::map<checks::Check, std::vector<std::string>> by;
  for (auto&& part : {checks::check_direction(d, ctx.table), checks::check_object_source(d, ctx.table),
                      checks::check_target_separation(d, rules), checks::check_future_exclusion(d, rules)})
    for (const auto& f : part) by[f.check].push_back(f.message);
  for (checks::Check c : {checks::Check::Direction, checks::Check::ObjectSource, checks::Check::TargetSeparation,
                          checks::Check::FutureExclusion})
    add_check(e, std::string(checks::check_name(c)), by[c]);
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

bool is_na(const std::string& s) {
  const std::string l = lower_alnum(s);
  return l == "n a" || l == "na" || l == "none" || l.empty();
}

Evaluation check_l3(const json& annotation, const FrameContext& ctx, const CdqaItem* item, const CdqaTemplate* tpl,
                    const Rules& rules, std::vector<std::string> schema_problems) {
  Evaluation e;
  e.annotation = annotation;
  run_five(e, draft_text("L3", annotation, {"answer", "reason"}), ctx, rules, std::move(schema_problems));
  if (!tpl || !item || !tpl->rule_computed()) return e;
  std::vector<std::string> msgs;
  const std::string final_answer = annotation.value("answer", std::string());
  const std::string drafted = annotation.value("drafted_answer", final_answer);
  if (!answer_agrees(*tpl, drafted, final_answer))
    msgs.push_back("the records give \"" + final_answer + "\" but the draft answered \"" + drafted +
                   "\"; the reason must support \"" + final_answer + "\"");
  // A reason naming another option and not the recomputed one argues against it.
  if (tpl->answer_form == "option") {
    const std::string reason = " " + lower_alnum(annotation.value("reason", std::string())) + " ";
    const bool names_final = reason.find(" " + lower_alnum(final_answer) + " ") != std::string::npos;
    for (const auto& opt : tpl->options)
      if (lower_alnum(opt) != lower_alnum(final_answer) && !names_final &&
          reason.find(" " + lower_alnum(opt) + " ") != std::string::npos)
        msgs.push_back("the reason says \"" + opt + "\" but the records give \"" + final_answer + "\"");
  }
  add_check(e, kRuleAnswerCheck, msgs);
  return e;
}

}  // namespace

bool answer_agrees(const CdqaTemplate& tpl, const std::string& drafted, const std::string& recomputed) {
  if (tpl.answer_form == "option") {
    const std::string d = lower_alnum(drafted), want = lower_alnum(recomputed);
    // "B" or "B. Farther": an option letter stands for that option.
    if (!d.empty() && std::isalpha(static_cast<unsigned char>(d[0])) && (d.size() == 1 || d[1] == ' ')) {
      const auto k = static_cast<size_t>(d[0] - 'a');
      if (k < tpl.options.size() && (d.size() == 1 || d.substr(2) == lower_alnum(tpl.options[k])))
        return lower_alnum(tpl.options[k]) == want;
    }
    return d == want;
  }
  if (tpl.answer_form == "distance") {
    if (is_na(recomputed) || is_na(drafted)) return is_na(recomputed) == is_na(drafted);
    const auto a = number_in(drafted), b = number_in(recomputed);
    return a && b && std::abs(std::round(*a * 10) - std::round(*b * 10)) < 0.5;
  }
  if (tpl.answer_form == "token_and_factor") {
    const auto a = ids_in(drafted), b = ids_in(recomputed);
    if (b.empty()) return a.empty();
    return !a.empty() && *a.begin() == *b.begin() && a.size() == 1;
  }
  return ids_in(drafted) == ids_in(recomputed);  // token lists
}

std::string l4_text(const json& l4, const Rules& rules) {
  static const char* kFields[] = {"scene_overview", "critical_objects_v2x", "decision_reasoning"};
  std::string s;
  for (size_t i = 0; i < 3; ++i) {
    const std::string heading = i < rules.l4.part_headings.size() ? rules.l4.part_headings[i] : "";
    s += (i ? "\n" : "") + heading + " " + l4.value(kFields[i], std::string());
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
  run_five(e, draft_text("L2", *j, lp.required), ctx, rules, problems);
  return e;
}

Evaluation evaluate_l3(const std::string& content, const FrameContext& ctx, const CdqaItem& item,
                       const CdqaTemplate& tpl, const PromptSet& p, const Rules& rules) {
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
  return check_l3(a, ctx, &item, &tpl, rules, problems);
}

Evaluation evaluate_l4(const std::string& content, const FrameContext& ctx, const PromptSet& p, const Rules& rules) {
  std::vector<std::string> problems;
  const LayerPrompt& lp = p.layer("L4");
  auto j = parse_object(content, lp, problems);
  if (!j) return unparsed(problems);
  Evaluation e;
  e.annotation = json::object();
  for (const auto& f : lp.required) e.annotation[f] = j->value(f, json(""));
  run_five(e, draft_text("L4", *j, {"scene_overview", "critical_objects_v2x", "decision_reasoning"}), ctx, rules,
           problems);
  return e;
}

Evaluation recheck(const std::string& layer, const json& annotation, const FrameContext& ctx, const CdqaItem* item,
                   const CdqaTemplate* tpl, const PromptSet& p, const Rules& rules) {
  Evaluation e;
  e.annotation = annotation;
  if (layer == "L2") {
    run_five(e, draft_text("L2", annotation, p.layer("L2").required), ctx, rules, {});
  } else if (layer == "L4") {
    std::vector<std::string> problems;
    const std::string role = annotation.value("trajectory_grounded_infra_role", std::string());
    const auto& allowed = p.layer("L4").schema["properties"]["trajectory_grounded_infra_role"]["enum"];
    if (std::find(allowed.begin(), allowed.end(), json(role)) == allowed.end())
      problems.push_back("field 'trajectory_grounded_infra_role' is '" + role + "', expected one of " + allowed.dump());
    run_five(e, draft_text("L4", annotation, {"scene_overview", "critical_objects_v2x", "decision_reasoning"}), ctx,
             rules, problems);
  } else {
    return check_l3(annotation, ctx, item, tpl, rules, {});
  }
  return e;
}

}  // namespace covlm::drafts

