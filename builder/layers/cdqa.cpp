#include "builder/layers/cdqa.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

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

struct Slots {
  int a = -1, b = -1, c = -1;  // catalog positions
};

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

std::vector<CatalogEntry> build_catalog(const std::vector<ObjectRecord>& objects, const CdqaRules& r) {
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
  return out;
}

FrameCdqa build_frame_cdqa(const FrameRecord& frame, const std::vector<ObjectRecord>& objects,
                           const PlanningTarget& plan, const TemplateSet& templates,
                           const Rules& rules) {
  const CdqaRules& r = rules.cdqa;
  FrameCdqa out;
  out.catalog = build_catalog(objects, r);
  const auto& cat = out.catalog;
  auto obj = [&](int k) -> const ObjectRecord& { return objects[static_cast<size_t>(cat[static_cast<size_t>(k)].object_index)]; };
  const int n = static_cast<int>(cat.size());

  // Queried objects (rules-v1): nearest non-parked ego-grounded / roadside-only within 80 m;
  // O_c the nearest remaining non-parked catalog object.
  Slots s;
  for (int k = 0; k < n; ++k) {
    const auto& o = obj(k);
    if (o.motion == MotionState::Parked || o.distance_m > r.query_max_distance_m) continue;
    if (s.a < 0 && ego_grounded(o.source)) s.a = k;
    if (s.b < 0 && o.source == SourceView::InfraOnly) s.b = k;
  }
  for (int k = 0; k < n; ++k)
    if (k != s.a && k != s.b && obj(k).motion != MotionState::Parked) {
      s.c = k;
      break;
    }

  std::vector<int> infra_only;
  for (int k = 0; k < n; ++k)
    if (obj(k).source == SourceView::InfraOnly) infra_only.push_back(k);

  auto neutral = [&](int k) { return k < 0 ? std::string() : cat[static_cast<size_t>(k)].token; };
  auto released = [&](int k) { return k < 0 ? std::string() : cat[static_cast<size_t>(k)].released_id; };
  auto slot_of = [&](const std::string& slot) { return slot == "O_a" ? s.a : slot == "O_c" ? s.c : s.b; };

  auto relative_distance = [&](CdqaItem& item, int k, const char* which) {
    if (k < 0) {
      item.rule_answer = "Unable to determine";
      item.eligible = false;
      item.exclusion_reason = std::string("ungrounded: no non-parked ") + which + " object within " +
                              format_distance(r.query_max_distance_m);
      return;
    }
    const auto& o = obj(k);
    item.rule_fields = {{"token", neutral(k)}, {"id", released(k)}, {"d0_m", round1(o.distance_m)},
                        {"motion_state", motion_state_name(o.motion)}};
    if (!o.future_distance_m) {
      item.rule_answer = "Unable to determine";
      item.eligible = false;
      item.exclusion_reason = "no future observation of the object and the ego at t0 + 3 s";
      return;
    }
    item.rule_fields["d3_m"] = round1(*o.future_distance_m);
    item.rule_answer = relative_distance_answer(o.distance_m, *o.future_distance_m, r);
  };

  for (const CdqaTemplate& t : templates.templates) {
    CdqaItem item;
    item.template_id = t.id;
    item.use = t.use;
    item.answer_source = t.answer_source;
    std::string qr = t.question, qn = t.question;
    for (const auto& slot : t.objects) {
      const int k = slot_of(slot);
      item.slot_tokens.push_back(neutral(k));
      const std::string ph = "<" + slot + ">";
      qr = replace_all(qr, ph, k < 0 ? "[none]" : "[" + released(k) + "]");
      qn = replace_all(qn, ph, k < 0 ? "[none]" : "[" + neutral(k) + "]");
    }
    item.question_released = qr;
    item.question_neutral = qn;

    if (t.id == "relative_distance_1") {
      relative_distance(item, s.a, "ego-grounded");
    } else if (t.id == "relative_distance_2") {
      relative_distance(item, s.b, "roadside-only");
    } else if (t.id == "maneuver_choice") {
      if (plan.complete) {
        item.rule_answer = std::string(maneuver_option_text(plan.maneuver));
        item.rule_fields = {{"option", std::string(1, plan.maneuver)},
                            {"dv_mps", round1(plan.v_last - plan.v_first)},
                            {"x6_m", round1(plan.waypoints[5].x())},
                            {"y6_m", round1(plan.waypoints[5].y())}};
      } else {
        item.eligible = false;
        item.exclusion_reason = "no complete 3 s horizon";
      }
    } else if (t.id == "roadside_only_identities") {
      json list = json::array();
      for (int k : infra_only) list.push_back(neutral(k));
      item.rule_answer = list;
      json ids = json::array();
      for (int k : infra_only) ids.push_back(released(k));
      item.rule_fields = {{"ids", ids}};
    } else if (t.id == "nearest_roadside_distance") {
      if (infra_only.empty()) {
        item.rule_answer = "N/A";
      } else {
        item.rule_answer = format_distance(obj(infra_only.front()).distance_m);
        item.rule_fields = {{"token", neutral(infra_only.front())}, {"id", released(infra_only.front())}};
      }
    } else if (t.id == "critical_roadside_object") {
      if (infra_only.empty()) {
        item.rule_answer = "N/A";
      } else {
        const int k = infra_only.front();
        item.rule_answer = {{"token", neutral(k)}, {"id", released(k)},
                            {"factor", "distance " + format_distance(obj(k).distance_m)}};
      }
    } else if (t.id == "scene_evidence_tier") {
      std::string tier = "Low";
      for (int k : infra_only) {
        const auto& o = obj(k);
        if (o.motion == MotionState::Parked) continue;
        if (o.distance_m <= r.tier_high_max_distance_m && o.y_forward >= r.tier_high_min_forward_m) {
          tier = "High";
          break;
        }
        if (o.distance_m <= r.tier_medium_max_distance_m) tier = "Medium";
      }
      item.rule_answer = tier;
    } else if (t.id == "decision_change") {
      const auto path = future_path(plan, r.decision_change_path_extension_m);
      std::string answer = "No";
      for (int k : infra_only) {
        const auto& o = obj(k);
        if (o.motion == MotionState::Parked) continue;
        const double lat = distance_to_polyline({o.x_lateral, o.y_forward}, path);
        if (lat <= r.decision_change_max_lateral_m) {
          answer = "Yes";
          item.rule_fields = {{"token", neutral(k)}, {"id", released(k)}, {"path_distance_m", round1(lat)}};
          break;
        }
      }
      item.rule_answer = answer;
    }
    out.items.push_back(std::move(item));
  }

  // The evaluation bundle: the same catalog and questions under each roadside-input condition;
  // only the roadside image slot changes (the shuffled donor is assigned at export).
  json catalog = json::array();
  for (int k = 0; k < n; ++k) {
    const auto& o = obj(k);
    catalog.push_back({{"token", neutral(k)}, {"category", o.category},
                       {"position", {round1(o.x_lateral), round1(o.y_forward)}},
                       {"distance_m", round1(o.distance_m)}});
  }
  json tasks = json::array();
  for (const EvalTask& task : templates.tasks) {
    std::string q = task.question;
    if (task.id == "ego_view_prediction") q = replace_all(q, "[O_e]", s.a < 0 ? "[none]" : "[" + neutral(s.a) + "]");
    if (task.id == "roadside_view_prediction") q = replace_all(q, "[O_r]", s.b < 0 ? "[none]" : "[" + neutral(s.b) + "]");
    json jt = {{"id", task.id}, {"kind", task.kind}, {"question", q}};
    if (!task.options.empty()) jt["options"] = task.options;
    if (!task.answer_format.empty()) jt["answer_format"] = task.answer_format;
    if (!task.option_definitions.empty()) jt["option_definitions"] = task.option_definitions;
    tasks.push_back(std::move(jt));
  }
  for (const auto& cond : templates.conditions) {
    json roadside;
    if (cond == "valid") roadside = {{"kind", "paired"}, {"path", frame.infra_image}};
    else if (cond == "ego_only") roadside = {{"kind", "none"}};
    else if (cond == "blank") roadside = {{"kind", "blank"}};
    else roadside = {{"kind", "shuffled"}, {"donor", "assigned at export"}};
    out.bundles.push_back({{"sample_id", frame.sample_id}, {"condition", cond},
                           {"ego_image", frame.ego_image}, {"roadside_image", roadside},
                           {"catalog", catalog}, {"tasks", tasks},
                           {"grounding_rule", templates.grounding_rule},
                           {"response_rule", templates.response_rule}});
  }
  return out;
}

}  // namespace covlm
