#include "builder/drafts/offline.h"

#include <cstdio>
#include <string_view>

#include "builder/drafts/answer_checks.h"
#include "builder/drafts/prompts.h"

namespace covlm::drafts {
namespace {

using json = nlohmann::json;

std::string m1(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f m", v);
  return b;
}

// "traffic_cone" -> "a traffic cone", "object" -> "an object": the category as a reader writes it.
std::string with_article(std::string category) {
  for (char& c : category)
    if (c == '_') c = ' ';
  const bool vowel = !category.empty() && std::string_view("aeiou").find(category.front()) != std::string_view::npos;
  return (vowel ? "an " : "a ") + category;
}

// "[E1] a car 12.3 m ahead on the left, going straight": one clause per object, so the
// direction check judges each object on its own.
std::string mention(const IdentifiedObject& o) {
  const ObjectRecord& r = *o.record;
  return "[" + o.id + "] " + with_article(r.category) + " " + m1(r.distance_m) + " " + position_phrase(r.position_bin) +
         ", " + motion_phrase(r.motion);
}

std::string list_objects(const std::vector<const IdentifiedObject*>& objs, size_t max_n) {
  std::string s;
  for (size_t i = 0; i < objs.size() && i < max_n; ++i) s += (i ? "; " : "") + mention(*objs[i]);
  if (objs.size() > max_n) s += "; and " + std::to_string(objs.size() - max_n) + " more further away";
  return s;
}

std::vector<const IdentifiedObject*> with_source(const FrameContext& ctx, std::initializer_list<SourceView> sources) {
  std::vector<const IdentifiedObject*> out;
  for (const auto& o : ctx.catalog)
    for (SourceView s : sources)
      if (o.record->source == s) out.push_back(&o);
  return out;
}

const IdentifiedObject* slot(const FrameContext& ctx, const CdqaItem& item, size_t k) {
  return k < item.slot_tokens.size() && !item.slot_tokens[k].empty() ? ctx.by_token(item.slot_tokens[k]) : nullptr;
}

std::string behavior_option(MotionState m) {
  switch (m) {
    case MotionState::Parked:
    case MotionState::StoppedAtSignal: return "Slow or stop";
    case MotionState::Turning: return "Change lane or turn";
    default: return "Continue";
  }
}

std::string risk_option(const ObjectRecord& r, const RecordConsistencyRules* rc) {
  const double high = rc ? rc->risk_high_max_distance_m : 30, low = rc ? rc->risk_low_min_distance_m : 60;
  if (r.motion == MotionState::Parked || r.distance_m > low) return "Low";
  return r.distance_m <= high ? "High" : "Medium";
}

std::string rule_reason(const FrameContext& ctx, const CdqaItem& item, const std::string& answer) {
  const json& f = item.rule_fields;
  std::string id = f.is_object() ? f.value("id", std::string()) : "";
  if (id.empty() && item.rule_answer.is_object()) id = item.rule_answer.value("id", std::string());
  if (item.template_id.rfind("relative_distance", 0) == 0) {
    if (!f.contains("d3_m")) return "[" + id + "] has no observation three seconds later, so its distance cannot be determined.";
    return "[" + id + "] is " + m1(f.value("d0_m", 0.0)) + " away now and " + m1(f.value("d3_m", 0.0)) +
           " three seconds later, so it will be " + answer + ".";
  }
  if (item.template_id == "maneuver_choice") return "The ego's own motion over the scene supports: " + answer + ".";
  if (item.template_id == "roadside_only_identities")
    return answer == "[]" ? "No object is matched only in the roadside view." : "These objects are matched only in the roadside view.";
  if (item.template_id == "nearest_roadside_distance")
    return id.empty() ? "No roadside-only object is in the catalog." : "[" + id + "] is the nearest roadside-only object.";
  if (item.template_id == "critical_roadside_object")
    return id.empty() ? "No roadside-only object is in the catalog." : "[" + id + "] is the nearest roadside-only object.";
  if (item.template_id == "decision_change")
    return answer == "Yes" ? "A moving roadside-only object lies close to the ego's path, so the roadside view constrains the decision."
                           : "No moving roadside-only object lies close to the ego's path.";
  if (item.template_id == "scene_evidence_tier") {
    const auto road = with_source(ctx, {SourceView::InfraOnly});
    return road.empty() ? "The roadside view adds no object."
                        : "The nearest roadside-only object, [" + road.front()->id + "], is " + m1(road.front()->record->distance_m) + " away.";
  }
  return "The object records give this answer.";
}

}  // namespace

json offline_l2(const FrameContext& ctx) {
  const auto ego = with_source(ctx, {SourceView::Both, SourceView::EgoOnly});
  const auto road = with_source(ctx, {SourceView::Both, SourceView::InfraOnly});
  const auto only_road = with_source(ctx, {SourceView::InfraOnly});
  json j;
  j["ego_view"] = ego.empty() ? std::string("The ego camera shows the road ahead with no annotated road user.")
                              : "The ego camera shows " + std::to_string(ego.size()) + " annotated road users: " +
                                    list_objects(ego, 6) + ".";
  j["roadside_view"] = ctx.frame.roadside_present
                           ? "The roadside camera overlooks the intersection and matches " +
                                 std::to_string(road.size()) + " road users, " + std::to_string(road.size() - only_road.size()) +
                                 " of them also seen from the ego."
                           : std::string("No roadside image is paired with this frame.");
  j["complementary_observations"] =
      only_road.empty() ? std::string("The roadside view adds no object beyond the ego view.")
                        : "The roadside view adds " + std::to_string(only_road.size()) +
                              " objects the ego does not see: " + list_objects(only_road, 6) + ".";
  return j;
}

json offline_l3(const FrameContext& ctx, const CdqaItem& item, const CdqaTemplate& tpl, const Rules& rules) {
  json j;
  if (tpl.rule_computed()) {
    const std::string a = released_answer_text(ctx, item);
    j["answer"] = a;
    j["reason"] = rule_reason(ctx, item, a);
    return j;
  }
  const IdentifiedObject* a = slot(ctx, item, 0);
  const std::string& t = item.template_id;
  if (!tpl.objects.empty() && !a) {
    j["answer"] = "N/A";
    j["reason"] = "The frame has no object for this question.";
    return j;
  }
  // With rules that hold behaviour and risk answers to the records, the offline answer is the
  // one the records give, so it passes record_consistency by construction.
  const RecordConsistencyRules* rc = rules.record_consistency ? &*rules.record_consistency : nullptr;
  if (is_behavior_template(t)) {
    std::optional<RecordedBehavior> recorded;
    if (rc) recorded = recorded_behavior(*a->record, *rc);
    j["answer"] = recorded ? recorded->option : behavior_option(a->record->motion);
    j["reason"] = "[" + a->id + "] is " + motion_phrase(a->record->motion) + ".";
  } else if (t == "risk_without_roadside") {
    // Without the roadside view an object only it sees gets no risk, unless its record rules
    // "Low" out.
    const bool unseen = a->record->source == SourceView::InfraOnly && (!rc || risk_inconsistency("Low", *a, *rc).empty());
    j["answer"] = unseen ? "Low" : risk_option(*a->record, rc);
    j["reason"] = unseen ? "Without the roadside view [" + a->id + "] is not observed, so no risk is attributed to it."
                         : "[" + a->id + "] is " + m1(a->record->distance_m) + " away.";
  } else if (t == "risk_with_roadside") {
    j["answer"] = risk_option(*a->record, rc);
    j["reason"] = "[" + a->id + "] is " + m1(a->record->distance_m) + " away and " + motion_phrase(a->record->motion) + ".";
  } else if (t == "attention_priority" || t == "counterfactual_priority") {
    std::vector<const IdentifiedObject*> ranked;
    if (t == "attention_priority") {
      for (size_t k = 0; k < item.slot_tokens.size(); ++k)
        if (const IdentifiedObject* o = slot(ctx, item, k)) ranked.push_back(o);
    } else {
      for (const IdentifiedObject* o : critical_objects(ctx, rules.l4))
        if (o != a) ranked.push_back(o);
    }
    std::stable_sort(ranked.begin(), ranked.end(),
                     [](auto* x, auto* y) { return x->record->distance_m < y->record->distance_m; });
    std::string s;
    for (const auto* o : ranked) s += (s.empty() ? "[" : ", [") + o->id + "]";
    j["answer"] = s.empty() ? "[]" : s;
    j["reason"] = t == "attention_priority" ? std::string("Nearer objects matter more to the immediate decision.")
                                            : "Without [" + a->id + "] the remaining critical objects keep their order by distance.";
  } else {
    // unsafe_maneuvers, critical_object_and_change: from the decision-change rule's facts.
    const auto only_road = with_source(ctx, {SourceView::InfraOnly});
    const CdqaItem* change = nullptr;
    for (const auto& i : ctx.cdqa)
      if (i.template_id == "decision_change") change = &i;
    const bool changes = change && change->rule_answer == json("Yes");
    const IdentifiedObject* nearest = only_road.empty() ? nullptr : only_road.front();
    if (t == "unsafe_maneuvers") {
      // The maneuver options' own texts (answer_form holds the list to them).
      j["answer"] = changes && nearest ? "Accelerate to clear intersection, Maintain current speed" : std::string("None");
      j["reason"] = changes && nearest ? "[" + nearest->id + "] lies near the ego's path." : std::string("No roadside-only object lies near the ego's path.");
    } else {
      j["answer"] = nearest ? "[" + nearest->id + "]: " + (changes ? "the ego must yield to it" : "no change to the decision")
                            : std::string("N/A");
      j["reason"] = nearest ? "[" + nearest->id + "] is the nearest roadside-only object." : std::string("No roadside-only object is in the catalog.");
    }
  }
  return j;
}

json offline_l4(const FrameContext& ctx, const Rules& rules) {
  const auto crit = critical_objects(ctx, rules.l4);
  std::vector<const IdentifiedObject*> road_crit;
  for (const auto* o : crit)
    if (o->record->source == SourceView::InfraOnly) road_crit.push_back(o);
  bool changes = false;
  for (const auto& i : ctx.cdqa)
    if (i.template_id == "decision_change") changes = i.rule_answer == nlohmann::json("Yes");
  json j;
  j["scene_overview"] = "An intersection scene with " + std::to_string(ctx.catalog.size()) +
                        " annotated road users; the roadside camera adds " +
                        std::to_string(with_source(ctx, {SourceView::InfraOnly}).size()) + " of them.";
  std::string objs;
  for (const auto* o : crit)
    objs += (objs.empty() ? "" : "; ") + mention(*o) + ", " + source_phrase(o->record->source);
  j["critical_objects_v2x"] = objs.empty() ? std::string("No object is close enough to be critical.") : objs + ".";
  std::string reason = "The ego " + command_phrase(ctx.plan ? ctx.plan->command : Command::Unknown) + ".";
  if (road_crit.empty()) reason += " The ego's own view covers the critical objects.";
  else reason += " The roadside view contributes " + std::to_string(road_crit.size()) + " critical objects the ego does not see" +
                 (changes ? ", and one of them lies near the ego's path." : ", which add context but do not constrain the path.");
  j["decision_reasoning"] = reason;
  j["trajectory_grounded_infra_role"] = road_crit.empty() ? "no_additional_evidence" : changes ? "decision_relevant" : "context_only";
  return j;
}

}  // namespace covlm::drafts
