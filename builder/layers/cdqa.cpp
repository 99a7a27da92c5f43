#include "builder/layers/cdqa.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <stdexcept>

#include "builder/util/sha256.h"

namespace covlm {
namespace {

using json = nlohmann::json;

bool in_catalog_source(SourceView s) { return s != SourceView::Unmatched; }
bool ego_grounded(SourceView s) { return s == SourceView::Both || s == SourceView::EgoOnly; }

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t pos = s.find(from); pos != std::string::npos; pos = s.find(from, pos + to.size()))
    s.replace(pos, from.size(), to);
  return s;
}

double round1(double v) { return std::round(v * 10.0) / 10.0; }

// Distance from point p to the polyline, in the plane.
double distance_to_polyline(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line) {
  double best = std::numeric_limits<double>::max();
  for (size_t i = 0; i + 1 < line.size(); ++i) {
    const Eigen::Vector2d a = line[i], b = line[i + 1];
    const Eigen::Vector2d ab = b - a;
    const double len2 = ab.squaredNorm();
    const double t = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
    best = std::min(best, (a + t * ab - p).norm());
  }
  return best;
}

// The ego's future path: the origin, the six waypoints, and 15 m more along the last heading
// (straight ahead when the ego does not move or has no complete horizon).
std::vector<Eigen::Vector2d> future_path(const PlanningTarget& plan, double extension) {
  std::vector<Eigen::Vector2d> path{Eigen::Vector2d::Zero()};
  Eigen::Vector2d dir(0, 1);
  if (plan.complete) {
    for (const auto& w : plan.waypoints) path.push_back(w);
    for (size_t i = path.size() - 1; i > 0; --i) {
      const Eigen::Vector2d d = path[i] - path[i - 1];
      if (d.norm() > 0.05) {
        dir = d.normalized();
        break;
      }
    }
  }
  path.push_back(path.back() + extension * dir);
  return path;
}

// A queried object: its catalog position, or -1 when the catalog is empty; `fallback` says which
// rule chose it when the slot's own rule had no candidate (the record is then ineligible).
struct Slot {
  int k = -1;
  std::string fallback;
};

struct Slots {
  Slot a, b, c;
};

// SHA-256("{sample_id}:{token}"), first 8 bytes big-endian: a pick that does not follow any
// quantity a question could print, and the same on every platform.
uint64_t hash_rank(const std::string& sample_id, const std::string& token) {
  const std::string hex = sha256_hex(sample_id + ":" + token);
  return std::stoull(hex.substr(0, 16), nullptr, 16);
}

constexpr const char* kNoObject = "(no object in this frame)";

// Everything the rule answers read, built once per frame.
struct RuleInputs {
  const FrameRecord& frame;
  const std::vector<ObjectRecord>& objects;
  const std::vector<CatalogEntry>& cat;
  const PlanningTarget& plan;
  const CdqaRules& r;
  Slots s;
  std::vector<int> infra_only;  // catalog positions, nearest first

  const ObjectRecord& obj(int k) const { return objects[static_cast<size_t>(cat[static_cast<size_t>(k)].object_index)]; }
  int n() const { return static_cast<int>(cat.size()); }
  std::string neutral(int k) const { return k < 0 ? std::string() : cat[static_cast<size_t>(k)].token; }
  std::string released(int k) const { return k < 0 ? std::string() : cat[static_cast<size_t>(k)].released_id; }
  bool moving(const ObjectRecord& o) const {
    if (r.tier_moving_states.empty()) return o.motion != MotionState::Parked;  // rules-v1
    const auto name = motion_state_name(o.motion);
    return std::find(r.tier_moving_states.begin(), r.tier_moving_states.end(), name) != r.tier_moving_states.end();
  }
  json unanswerable() const { return r.null_when_unanswerable ? json() : json("Unable to determine"); }
};

int nearest_of(const std::vector<int>& candidates) { return candidates.empty() ? -1 : candidates.front(); }

int roadside_pick(const RuleInputs& in, std::vector<int> candidates) {
  if (candidates.empty()) return -1;
  if (in.r.roadside_slot == RoadsideSlotRule::Nearest) return candidates.front();
  // With two or more candidates the nearest roadside-only object is never the one asked about:
  // its distance is the answer of "nearest roadside distance".
  if (candidates.size() >= 2 && !in.infra_only.empty())
    std::erase(candidates, in.infra_only.front());
  int best = -1;
  uint64_t best_rank = 0;
  for (int k : candidates) {
    const uint64_t rank = hash_rank(in.frame.sample_id, in.obj(k).coop_token);
    if (best < 0 || rank < best_rank) best = k, best_rank = rank;
  }
  return best;
}

Slots select_slots(const RuleInputs& in) {
  const CdqaRules& r = in.r;
  const std::string range = format_distance(r.query_max_distance_m);
  auto where = [&](auto&& keep) {
    std::vector<int> out;
    for (int k = 0; k < in.n(); ++k)
      if (keep(k, in.obj(k))) out.push_back(k);
    return out;
  };
  auto queryable = [&](const ObjectRecord& o) {
    return o.motion != MotionState::Parked && o.distance_m <= r.query_max_distance_m;
  };
  Slots s;
  // O_a: the nearest non-parked ego-grounded object within range; O_r: the roadside pick.
  s.a.k = nearest_of(where([&](int, const ObjectRecord& o) { return ego_grounded(o.source) && queryable(o); }));
  s.b.k = roadside_pick(in, where([&](int, const ObjectRecord& o) {
                          return o.source == SourceView::InfraOnly && queryable(o);
                        }));
  if (r.slot_fallback) {
    if (s.a.k < 0) {
      s.a.k = nearest_of(where([&](int, const ObjectRecord& o) { return ego_grounded(o.source); }));
      s.a.fallback = "no non-parked ego-view object within " + range + "; the nearest ego-view catalog object";
    }
    if (s.a.k < 0 && in.n() > 0) {
      s.a.k = 0;
      s.a.fallback = "no ego-view object in the catalog; the nearest catalog object";
    }
    if (s.b.k < 0) {
      s.b.k = roadside_pick(in, where([&](int, const ObjectRecord& o) { return o.source == SourceView::InfraOnly; }));
      s.b.fallback = "no non-parked roadside-only object within " + range +
                     "; the SHA-256 pick among the roadside-only catalog objects";
    }
    if (s.b.k < 0 && in.n() > 0) {
      s.b.k = roadside_pick(in, where([](int, const ObjectRecord&) { return true; }));
      s.b.fallback = "no roadside-only object in the catalog; the SHA-256 pick among all catalog objects";
    }
    auto other = [&](int k) { return k != s.a.k && k != s.b.k; };
    s.c.k = nearest_of(where([&](int k, const ObjectRecord& o) { return other(k) && queryable(o); }));
    if (s.c.k < 0) {
      s.c.k = nearest_of(where([&](int k, const ObjectRecord&) { return other(k); }));
      s.c.fallback = "no third non-parked object within " + range + "; the nearest remaining catalog object";
    }
    if (s.c.k < 0 && in.n() > 0) {
      s.c.k = 0;
      s.c.fallback = "no third catalog object; the nearest catalog object";
    }
    if (in.n() == 0)
      for (Slot* x : {&s.a, &s.b, &s.c}) x->fallback = "the catalog is empty";
  } else {
    // rules-v1: O_c is the nearest remaining non-parked object at any distance; no fallback.
    for (int k = 0; k < in.n(); ++k)
      if (k != s.a.k && k != s.b.k && in.obj(k).motion != MotionState::Parked) {
        s.c.k = k;
        break;
      }
  }
  return s;
}

const Slot& slot_named(const Slots& s, const std::string& name) {
  return name == "O_a" ? s.a : name == "O_c" ? s.c : s.b;  // O_b and O_r are one slot
}

std::string slot_text(const RuleInputs& in, int k, bool released) {
  if (k < 0) return in.r.slot_fallback ? kNoObject : "[none]";
  return "[" + (released ? in.released(k) : in.neutral(k)) + "]";
}

// ---- The rule answers, one function per rule-computed template ------------------------------

void relative_distance(const RuleInputs& in, CdqaItem& item, const Slot& slot, const char* which) {
  const int k = slot.k;
  if (k < 0) {
    item.rule_answer = in.unanswerable();
    item.eligible = false;
    item.exclusion_reason = in.r.slot_fallback ? "ungrounded: " + slot.fallback
                                               : std::string("ungrounded: no non-parked ") + which +
                                                     " object within " + format_distance(in.r.query_max_distance_m);
    return;
  }
  const auto& o = in.obj(k);
  item.rule_fields = {{"token", in.neutral(k)}, {"id", in.released(k)}, {"d0_m", round1(o.distance_m)},
                      {"motion_state", motion_state_name(o.motion)}};
  if (!slot.fallback.empty()) {
    item.eligible = false;
    item.exclusion_reason = "ungrounded: " + slot.fallback;
  }
  if (!o.future_distance_m) {
    item.rule_answer = in.unanswerable();
    item.eligible = false;
    if (item.exclusion_reason.empty())
      item.exclusion_reason = "no future observation of the object and the ego at t0 + 3 s";
    return;
  }
  item.rule_fields["d3_m"] = round1(*o.future_distance_m);
  item.rule_answer = relative_distance_answer(o.distance_m, *o.future_distance_m, in.r);
}

void answer_relative_distance_1(const RuleInputs& in, CdqaItem& item) {
  relative_distance(in, item, in.s.a, "ego-grounded");
}
void answer_relative_distance_2(const RuleInputs& in, CdqaItem& item) {
  relative_distance(in, item, in.s.b, "roadside-only");
}

void answer_maneuver_choice(const RuleInputs& in, CdqaItem& item) {
  const PlanningTarget& plan = in.plan;
  if (!plan.complete) {
    item.rule_answer = json();  // no answer exists (JSON null, never the string "null")
    item.eligible = false;
    item.exclusion_reason = "no complete 3 s horizon";
    return;
  }
  item.rule_answer = std::string(maneuver_option_text(plan.maneuver));
  item.rule_fields = {{"option", std::string(1, plan.maneuver)},
                      {"dv_mps", round1(plan.v_last - plan.v_first)},
                      {"x6_m", round1(plan.waypoints[5].x())},
                      {"y6_m", round1(plan.waypoints[5].y())}};
}

void answer_roadside_only_identities(const RuleInputs& in, CdqaItem& item) {
  json list = json::array(), ids = json::array();
  for (int k : in.infra_only) {
    list.push_back(in.neutral(k));
    ids.push_back(in.released(k));
  }
  item.rule_answer = list;
  item.rule_fields = {{"ids", ids}};
}

void answer_nearest_roadside_distance(const RuleInputs& in, CdqaItem& item) {
  if (in.infra_only.empty()) {
    item.rule_answer = "N/A";
    return;
  }
  const int k = in.infra_only.front();
  item.rule_answer = format_distance(in.obj(k).distance_m);
  item.rule_fields = {{"token", in.neutral(k)}, {"id", in.released(k)}};
}

void answer_critical_roadside_object(const RuleInputs& in, CdqaItem& item) {
  if (in.infra_only.empty()) {
    item.rule_answer = "N/A";
    return;
  }
  const int k = in.infra_only.front();
  item.rule_answer = {{"token", in.neutral(k)}, {"id", in.released(k)},
                      {"factor", "distance " + format_distance(in.obj(k).distance_m)}};
}

void answer_scene_evidence_tier(const RuleInputs& in, CdqaItem& item) {
  std::string tier = "Low";
  for (int k : in.infra_only) {
    const auto& o = in.obj(k);
    if (!in.moving(o)) continue;
    if (o.distance_m <= in.r.tier_high_max_distance_m && o.y_forward >= in.r.tier_high_min_forward_m) {
      tier = "High";
      break;
    }
    if (o.distance_m <= in.r.tier_medium_max_distance_m) tier = "Medium";
  }
  item.rule_answer = tier;
}

void answer_decision_change(const RuleInputs& in, CdqaItem& item) {
  const auto path = future_path(in.plan, in.r.decision_change_path_extension_m);
  std::string answer = "No";
  for (int k : in.infra_only) {
    const auto& o = in.obj(k);
    if (o.motion == MotionState::Parked) continue;
    const double lat = distance_to_polyline({o.x_lateral, o.y_forward}, path);
    if (lat <= in.r.decision_change_max_lateral_m) {
      answer = "Yes";
      item.rule_fields = {{"token", in.neutral(k)}, {"id", in.released(k)}, {"path_distance_m", round1(lat)}};
      break;
    }
  }
  item.rule_answer = answer;
}

using RuleAnswerFn = void (*)(const RuleInputs&, CdqaItem&);

// The one home of the rule-computed templates: load_templates() refuses a templates file with a
// rule template that is not here (has_rule_answer), so no template can get a silent null answer.
const std::map<std::string_view, RuleAnswerFn>& rule_answer_table() {
  static const std::map<std::string_view, RuleAnswerFn> table = {
      {"relative_distance_1", answer_relative_distance_1},
      {"relative_distance_2", answer_relative_distance_2},
      {"maneuver_choice", answer_maneuver_choice},
      {"roadside_only_identities", answer_roadside_only_identities},
      {"nearest_roadside_distance", answer_nearest_roadside_distance},
      {"critical_roadside_object", answer_critical_roadside_object},
      {"scene_evidence_tier", answer_scene_evidence_tier},
      {"decision_change", answer_decision_change},
  };
  return table;
}

// What the prompt says about the images, by how many a condition shows: blank and shuffled read
// exactly as valid does, so the text never tells the model which control it is in.
std::string image_note(Condition c) {
  for (const auto& e : kConditionTable)
    if (e.condition == c && !e.shows_roadside_image)
      return "The image is the annotated ego view. No roadside image is given.";
  return "The first image is the annotated ego view; the second is the annotated matched roadside view.";
}

}  // namespace

std::string format_distance(double d) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f m", d);
  return buf;
}

std::string relative_distance_answer(double d0, double d3, const CdqaRules& r) {
  const double m = std::max(r.relative_distance_min_margin_m, r.relative_distance_margin_ratio * d0);
  if (d3 < d0 - m) return "Closer";
  if (d3 > d0 + m) return "Farther";
  return "Roughly the same";
}

std::vector<CatalogEntry> build_catalog(const std::string& sample_id, const std::vector<ObjectRecord>& objects,
                                        const CdqaRules& r) {
  std::vector<int> idx;
  for (int i = 0; i < static_cast<int>(objects.size()); ++i) {
    const auto& o = objects[static_cast<size_t>(i)];
    if (in_catalog_source(o.source) && o.distance_m <= r.catalog_max_distance_m) idx.push_back(i);
  }
  std::stable_sort(idx.begin(), idx.end(), [&](int x, int y) {
    return objects[static_cast<size_t>(x)].distance_m < objects[static_cast<size_t>(y)].distance_m;
  });
  std::vector<CatalogEntry> out;
  int e = 0, in = 0;
  for (size_t k = 0; k < idx.size(); ++k) {
    const auto& o = objects[static_cast<size_t>(idx[k])];
    CatalogEntry c;
    c.token = "O" + std::to_string(k + 1);
    c.released_id = ego_grounded(o.source) ? "E" + std::to_string(++e) : "I" + std::to_string(++in);
    c.object_index = idx[k];
    out.push_back(std::move(c));
  }
  if (r.token_scheme == TokenScheme::Sha256Mod900) assign_hash_tokens(sample_id, objects, out);
  return out;
}

void assign_hash_tokens(const std::string& sample_id, const std::vector<ObjectRecord>& objects,
                        std::vector<CatalogEntry>& catalog) {
  if (catalog.size() > kTokenSpace)
    throw std::runtime_error("frame " + sample_id + ": " + std::to_string(catalog.size()) +
                             " catalog-eligible objects, but the tokens O100-O999 name at most " +
                             std::to_string(kTokenSpace) + " (the token space is full)");
  std::vector<std::pair<uint64_t, size_t>> order;
  for (size_t k = 0; k < catalog.size(); ++k)
    order.push_back({hash_rank(sample_id, objects[static_cast<size_t>(catalog[k].object_index)].coop_token), k});
  std::sort(order.begin(), order.end());
  std::array<bool, kTokenSpace> taken{};
  for (const auto& [h, k] : order) {
    size_t n = static_cast<size_t>(h % kTokenSpace);
    while (taken[n]) n = (n + 1) % kTokenSpace;  // the next free number, wrapping 999 -> 100
    taken[n] = true;
    catalog[k].token = "O" + std::to_string(100 + n);
  }
}

FrameCdqa build_frame_cdqa(const FrameRecord& frame, const std::vector<ObjectRecord>& objects,
                           const PlanningTarget& plan, const TemplateSet& templates,
                           const Rules& rules) {
  FrameCdqa out;
  out.catalog = build_catalog(frame.sample_id, objects, rules.cdqa);
  RuleInputs in{frame, objects, out.catalog, plan, rules.cdqa, {}, {}};
  for (int k = 0; k < in.n(); ++k)
    if (in.obj(k).source == SourceView::InfraOnly) in.infra_only.push_back(k);
  in.s = select_slots(in);
  const auto& table = rule_answer_table();

  for (const CdqaTemplate& t : templates.templates) {
    CdqaItem item;
    item.template_id = t.id;
    item.use = t.use;
    item.answer_source = t.answer_source;
    std::string qr = t.question, qn = t.question;
    std::string fallback;
    for (const auto& name : t.objects) {
      const Slot& slot = slot_named(in.s, name);
      item.slot_tokens.push_back(in.neutral(slot.k));
      if (fallback.empty()) fallback = slot.fallback;
      const std::string ph = "<" + name + ">";
      qr = replace_all(qr, ph, slot_text(in, slot.k, true));
      qn = replace_all(qn, ph, slot_text(in, slot.k, false));
    }
    item.question_released = qr;
    item.question_neutral = qn;
    if (t.rule_computed()) {
      const auto fn = table.find(t.id);
      if (fn == table.end())  // load_templates() refuses such a file; a hand-built set may not
        throw std::runtime_error("CDQA template '" + t.id + "' is rule-computed but has no rule answer");
      fn->second(in, item);
    }
    if (!fallback.empty() && item.exclusion_reason.empty()) {
      item.eligible = false;
      item.exclusion_reason = "ungrounded: " + fallback;
    }
    out.items.push_back(std::move(item));
  }

  // The evaluation bundle: the same catalog and questions under each roadside-input condition;
  // only the roadside image slot changes (the images and the shuffled donor are assigned at export).
  // rules-v3 lists only what the ego side knows: a roadside-only object is named, with its
  // distance, by the roadside view's labels and nowhere in the text.
  json catalog = json::array();
  for (int k = 0; k < in.n(); ++k) {
    const auto& o = in.obj(k);
    if (rules.cdqa.catalog_ego_grounded_only && !ego_grounded(o.source)) continue;
    catalog.push_back({{"token", in.neutral(k)}, {"category", o.category},
                       {"position", {round1(o.x_lateral), round1(o.y_forward)}},
                       {"distance_m", round1(o.distance_m)}});
  }
  json tasks = json::array();
  for (const EvalTask& task : templates.tasks) {
    std::string q = task.question;
    if (task.id == "ego_view_prediction") q = replace_all(q, "[O_e]", slot_text(in, in.s.a.k, false));
    if (task.id == "roadside_view_prediction") q = replace_all(q, "[O_r]", slot_text(in, in.s.b.k, false));
    json jt = {{"id", task.id}, {"kind", task.kind}, {"question", q}};
    if (!task.options.empty()) jt["options"] = task.options;
    if (!task.answer_format.empty()) jt["answer_format"] = task.answer_format;
    if (!task.option_definitions.empty()) jt["option_definitions"] = task.option_definitions;
    tasks.push_back(std::move(jt));
  }
  for (const Condition cond : templates.conditions) {
    json roadside;
    switch (cond) {
      case Condition::Valid: roadside = {{"kind", "paired"}, {"path", frame.infra_image}}; break;
      case Condition::EgoOnly: roadside = {{"kind", "none"}}; break;
      case Condition::Blank: roadside = {{"kind", "blank"}}; break;
      case Condition::Shuffled: roadside = {{"kind", "shuffled"}, {"donor", "assigned at export"}}; break;
    }
    json b = {{"sample_id", frame.sample_id}, {"condition", condition_name(cond)},
              {"ego_image", frame.ego_image}, {"roadside_image", roadside},
              {"catalog", catalog}, {"tasks", tasks},
              {"grounding_rule", templates.grounding_rule},
              {"response_rule", templates.response_rule}};
    if (rules.views.enabled) b["image_note"] = image_note(cond);
    if (rules.cdqa.catalog_ego_grounded_only) b["catalog_scope"] = kEgoSideCatalog;
    out.bundles.push_back(std::move(b));
  }
  return out;
}

bool has_rule_answer(std::string_view template_id) { return rule_answer_table().count(template_id) > 0; }

}  // namespace covlm
