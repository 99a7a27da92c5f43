#include "builder/drafts/answer_checks.h"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <regex>
#include <set>

#include "builder/drafts/evaluate.h"
#include "builder/util/utf8.h"

namespace covlm::drafts {
namespace {

using json = nlohmann::json;

std::string quoted(const std::string& s) { return "\"" + (s.size() > 80 ? utf8_prefix(s, 77) + "..." : s) + "\""; }

std::string joined(const std::vector<std::string>& v, const std::string& sep) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : sep) + x;
  return s;
}

std::string bracketed(const std::vector<std::string>& ids) {
  std::vector<std::string> b;
  for (const auto& id : ids) b.push_back("[" + id + "]");
  return b.empty() ? "[]" : joined(b, ", ");
}

const IdentifiedObject* subject_of(const FrameContext& ctx, const CdqaItem& item) {
  return !item.slot_tokens.empty() && !item.slot_tokens[0].empty() ? ctx.by_token(item.slot_tokens[0]) : nullptr;
}

// The model's own answer: for a rule-computed template it is kept beside the recomputed one.
// nullopt when it is not a string (the schema check reports that).
std::optional<std::string> drafted_answer(const CheckInput& in) {
  const json& a = in.annotation;
  const char* field = in.tpl->rule_computed() && a.contains("drafted_answer") ? "drafted_answer" : "answer";
  if (!a.is_object() || !a.contains(field) || !a[field].is_string()) return std::nullopt;
  return a[field].get<std::string>();
}

std::string fixed1(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f", v);
  return b;
}

std::vector<std::string> infra_only_ids(const FrameContext& ctx) {
  std::vector<std::string> out;
  for (const auto& o : ctx.catalog)
    if (o.record && o.record->source == SourceView::InfraOnly) out.push_back(o.id);
  return out;
}

// A list answer's pieces: a JSON list of strings, or text split at commas, semicolons, new
// lines and " and ".
std::optional<std::vector<std::string>> list_items(const std::string& answer) {
  std::vector<std::string> out;
  const json j = json::parse(answer, nullptr, false);
  if (j.is_array()) {
    for (const auto& e : j) {
      if (!e.is_string()) return std::nullopt;
      out.push_back(e.get<std::string>());
    }
    return out;
  }
  static const std::regex kSep("\\s*(,|;|\\n|\\band\\b|>)\\s*", std::regex::icase);
  std::string text = answer;
  for (auto it = std::sregex_token_iterator(text.begin(), text.end(), kSep, -1); it != std::sregex_token_iterator(); ++it) {
    std::string piece = it->str();
    piece.erase(0, piece.find_first_not_of(" \t-*\"'"));
    while (!piece.empty() && std::string(" \t.\"'").find(piece.back()) != std::string::npos) piece.pop_back();
    if (!piece.empty()) out.push_back(piece);
  }
  return out;
}

std::vector<std::string> token_list_failures(const CheckInput& in, const std::string& answer,
                                             const IdentifiedObject* subject) {
  std::vector<std::string> f;
  const auto ids = id_list(answer);
  if (!ids) return {quoted(answer) + " is not a list of object ids such as [E1], [I2] ([] for none)"};
  std::set<std::string> seen;
  for (const auto& id : *ids) {
    if (!in.ctx.table.count(id)) f.push_back("[" + id + "] is not an object of this frame");
    if (!seen.insert(id).second) f.push_back("[" + id + "] is listed twice");
  }
  if (in.tpl->id == "attention_priority") {
    std::vector<std::string> named;
    for (const auto& t : in.item->slot_tokens)
      if (const IdentifiedObject* o = t.empty() ? nullptr : in.ctx.by_token(t)) named.push_back(o->id);
    const std::set<std::string> want(named.begin(), named.end());
    if (seen != want || ids->size() != named.size())
      f.push_back("the answer must rank exactly the objects the question names, each once (" + bracketed(named) +
                  "); it gives " + quoted(answer));
  }
  // The ranking if the object were not visible leaves it out.
  if (in.tpl->id == "counterfactual_priority" && subject && seen.count(subject->id))
    f.push_back("the ranking without [" + subject->id + "] lists [" + subject->id + "]");
  return f;
}

std::vector<std::string> open_list_failures(const CheckInput& in, const std::string& answer) {
  const CdqaTemplate* choice = in.templates ? in.templates->find("maneuver_choice") : nullptr;
  if (!choice || is_na(answer)) return {};
  const auto items = list_items(answer);
  if (!items) return {quoted(answer) + " is not a list of maneuvers"};
  std::vector<std::string> f;
  for (const auto& it : *items)
    if (std::none_of(choice->options.begin(), choice->options.end(),
                     [&](const std::string& o) { return lower_alnum(o) == lower_alnum(it); }))
      f.push_back(quoted(it) + " is not one of the maneuvers (" + joined(choice->options, "; ") + "); list those that " +
                  "would be unsafe, or None");
  return f;
}

std::vector<std::string> token_first_failures(const CheckInput& in, const std::string& answer,
                                              const std::string& recomputed) {
  const auto infra = infra_only_ids(in.ctx);
  if (is_na(answer)) {
    if (infra.empty() || (in.tpl->rule_computed() && is_na(recomputed))) return {};
    return {"the answer is N/A but the frame has roadside-only objects (" + bracketed(infra) + ")"};
  }
  static const std::regex kLead("^\\s*\\[?\\s*([EIei][0-9]+)\\s*\\]?");
  std::smatch m;
  if (!std::regex_search(answer, m, kLead))
    return {quoted(answer) + " must start with a roadside-only object id such as [I1]" +
            (infra.empty() ? std::string(", or be N/A: this frame has none") : "")};
  std::string id = m[1].str();
  id[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(id[0])));
  const auto it = in.ctx.table.find(id);
  if (it == in.ctx.table.end()) return {"[" + id + "] is not an object of this frame"};
  if (it->second.source != "infra_only")
    return {"[" + id + "] is not a roadside-only object (its source is " + it->second.source + "); the roadside-only " +
            "objects are " + bracketed(infra)};
  return {};
}

}  // namespace

bool is_behavior_template(const std::string& id) { return id == "object_behavior_1" || id == "object_behavior_2"; }
bool is_risk_template(const std::string& id) { return id == "risk_without_roadside" || id == "risk_with_roadside"; }

std::optional<std::vector<std::string>> id_list(const std::string& answer) {
  if (is_na(answer)) return std::vector<std::string>{};
  const auto items = list_items(answer);
  if (!items) return std::nullopt;
  static const std::regex kId("^\\[?\\s*([EI][0-9]+)\\s*\\]?$");
  std::vector<std::string> out;
  for (const auto& it : *items) {
    // "[E1] [I2]" without a comma is two ids.
    std::string rest = it;
    static const std::regex kSpaced("\\]\\s+\\[");
    rest = std::regex_replace(rest, kSpaced, "],[");
    size_t from = 0;
    while (from <= rest.size()) {
      const size_t to = std::min(rest.find(',', from), rest.size());
      std::string one = rest.substr(from, to - from);
      std::smatch m;
      if (!std::regex_match(one, m, kId)) return std::nullopt;
      out.push_back(m[1].str());
      from = to + 1;
    }
  }
  return out;
}

std::optional<RecordedBehavior> recorded_behavior(const ObjectRecord& o, const RecordConsistencyRules& r) {
  if (!o.future_speed_mps || !o.future_heading_change_deg || !o.future_lateral_m) return std::nullopt;
  const double v0 = o.speed_mps, v3 = *o.future_speed_mps;
  RecordedBehavior b;
  b.why = "speed " + fixed1(v0) + " m/s now, " + fixed1(v3) + " m/s 3 s later; heading change " +
          fixed1(*o.future_heading_change_deg) + " deg; " + fixed1(*o.future_lateral_m) + " m sideways";
  if (v3 < std::max(r.slow_max_speed_mps, r.slow_max_speed_ratio * v0)) b.option = "Slow or stop";
  else if (*o.future_heading_change_deg >= r.turn_min_heading_change_deg || *o.future_lateral_m >= r.turn_min_lateral_m)
    b.option = "Change lane or turn";
  else if (v3 - v0 >= r.accelerate_min_speed_gain_mps) b.option = "Accelerate";
  else b.option = "Continue";
  return b;
}

std::string risk_inconsistency(const std::string& option, const IdentifiedObject& o, const RecordConsistencyRules& r) {
  const bool parked = o.record->motion == MotionState::Parked;
  const std::string is = "it is " + motion_phrase(o.record->motion) + ", " + fixed1(o.record->distance_m) + " m away";
  const std::string opt = lower_alnum(option);
  if (opt == "high" && (parked || o.record->distance_m > r.risk_high_max_distance_m))
    return "\"High\" needs [" + o.id + "] non-parked within " + fixed1(r.risk_high_max_distance_m) + " m; " + is;
  if (opt == "low" && !parked && o.record->distance_m <= r.risk_low_min_distance_m)
    return "\"Low\" needs [" + o.id + "] parked or beyond " + fixed1(r.risk_low_min_distance_m) + " m; " + is;
  return "";
}

CheckOutcome check_answer_form(const CheckInput& in) {
  if (in.layer != "L3" || !in.item || !in.tpl) return {false, {}};
  const CdqaTemplate& t = *in.tpl;
  const auto answer = drafted_answer(in);
  if (!answer) return {false, {}};
  const std::string recomputed = t.rule_computed() && in.annotation.contains("answer") && in.annotation["answer"].is_string()
                                     ? in.annotation["answer"].get<std::string>()
                                     : "";
  // An answer that says what the records give has its form (rule_answer judges the rest).
  if (t.rule_computed() && answer_agrees(t, *answer, recomputed)) return {};
  const IdentifiedObject* subject = subject_of(in.ctx, *in.item);
  if (!t.objects.empty() && !subject) {
    if (is_na(*answer)) return {};
    return {true, {"the frame has no object for this question: the records give \"N/A\", not " + quoted(*answer)}};
  }
  std::vector<std::string> f;
  if (t.answer_form == "option") {
    if (!option_index(t.options, *answer))
      f.push_back(quoted(*answer) + " is not one of the options (" + joined(t.options, "; ") + "), by letter or by text");
  } else if (t.answer_form == "token_list") {
    f = token_list_failures(in, *answer, subject);
  } else if (t.answer_form == "open_list") {
    f = open_list_failures(in, *answer);
  } else if (t.answer_form == "token_and_text" || t.answer_form == "token_and_factor") {
    f = token_first_failures(in, *answer, recomputed);
  } else if (t.answer_form == "distance") {
    static const std::regex kDistance("^\\s*[0-9]+(\\.[0-9]+)?\\s*(m|metres|meters)?\\s*\\.?\\s*$", std::regex::icase);
    if (!is_na(*answer) && !std::regex_match(*answer, kDistance))
      f.push_back(quoted(*answer) + " is not a distance such as \"7.3 m\" or N/A");
  }
  return {true, f};
}

CheckOutcome check_record_consistency(const CheckInput& in) {
  if (!in.rules.record_consistency || in.layer != "L3" || !in.item || !in.tpl) return {false, {}};
  const bool behavior = is_behavior_template(in.tpl->id), risk = is_risk_template(in.tpl->id);
  if (!behavior && !risk) return {false, {}};
  const IdentifiedObject* subject = subject_of(in.ctx, *in.item);
  const auto answer = drafted_answer(in);
  if (!subject || !subject->record || !answer) return {false, {}};
  // An answer that is no option is answer_form's to report.
  const auto k = option_index(in.tpl->options, *answer);
  if (!k) return {false, {}};
  const std::string& chosen = in.tpl->options[*k];
  const RecordConsistencyRules& r = *in.rules.record_consistency;
  if (behavior) {
    const auto b = recorded_behavior(*subject->record, r);
    if (!b) return {false, {}};  // not observed 3 s later: not applicable
    if (b->option == chosen) return {};
    return {true, {"the records give \"" + b->option + "\" for [" + subject->id + "] over the next 3 s (" + b->why +
                   "), not \"" + chosen + "\""}};
  }
  const std::string why = risk_inconsistency(chosen, *subject, r);
  return {true, why.empty() ? std::vector<std::string>{} : std::vector<std::string>{why}};
}

}  // namespace covlm::drafts
