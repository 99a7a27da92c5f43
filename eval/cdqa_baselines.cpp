#include "eval/cdqa_baselines.h"

#include <algorithm>
#include <array>
#include <cstdlib>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <map>
#include <regex>

namespace covlm::eval {
namespace {

using json = nlohmann::json;

struct CatalogObject {
  std::string token;
  double x = 0, y = 0, d = 0;
};

// A label as the drawing recorded it: token and, on rules-v3 views, the printed distance.
struct DrawnLabel {
  std::string token, distance;  // distance "" when the label reads the token only
  double d = 0;
};

// What a reader can take from one prompt row: the text, and (the label reader only) the labels
// drawn on the images the row shows after the first.
struct PromptView {
  std::string sample_id, condition;
  std::vector<CatalogObject> catalog;  // as printed, nearest first
  const CatalogObject* o_e = nullptr;  // the ego-view question's token
  const CatalogObject* o_r = nullptr;  // the roadside-view question's token
  std::vector<std::string> question_tokens;  // tokens the questions name and the catalog does not list
  std::vector<std::string> images;           // as the row lists them, the ego view first
  std::vector<DrawnLabel> later_labels;      // drawn on images[1..]
  std::map<std::string, std::vector<std::string>> options;  // task -> option texts ("Closer")
};

std::string option_text(const std::string& o) {
  // "A. Closer" -> "Closer"; "Yes" stays.
  if (o.size() > 3 && o[1] == '.' && o[2] == ' ') return o.substr(3);
  return o;
}

const CatalogObject* token_in(const std::string& question, const std::vector<CatalogObject>& cat) {
  static const std::regex re(R"(\[(O[0-9]+)\])");
  std::smatch m;
  if (!std::regex_search(question, m, re)) return nullptr;
  for (const auto& o : cat)
    if (o.token == m[1].str()) return &o;
  return nullptr;
}

bool listed(const std::vector<CatalogObject>& cat, const std::string& token) {
  return std::any_of(cat.begin(), cat.end(), [&](const CatalogObject& o) { return o.token == token; });
}

void add_question_tokens(const std::string& question, PromptView& p) {
  static const std::regex re(R"(\[(O[0-9]+)\])");
  for (auto it = std::sregex_iterator(question.begin(), question.end(), re); it != std::sregex_iterator(); ++it) {
    const std::string t = (*it)[1].str();
    if (!listed(p.catalog, t) && std::find(p.question_tokens.begin(), p.question_tokens.end(), t) == p.question_tokens.end())
      p.question_tokens.push_back(t);
  }
}

std::string file_name(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

// cdqa_eval/views.jsonl by image file name (the prompts name images behind --release-prefix).
std::map<std::string, std::vector<DrawnLabel>> read_views(std::string_view text) {
  std::map<std::string, std::vector<DrawnLabel>> out;
  if (text.empty()) return out;
  std::vector<InputProblem> problems;
  const auto rows = parse_jsonl(text, "cdqa_eval/views.jsonl", problems);
  if (!problems.empty()) throw InputError(problems);
  for (const auto& r : rows) {
    const json& j = r.value;
    if (!j.contains("image") || !j["image"].is_string() || !j.contains("labels") || !j["labels"].is_array())
      throw InputError({{"cdqa_eval/views.jsonl", r.line, "image/labels", "a view row with an image and its labels"}});
    auto& labels = out[file_name(j["image"].get<std::string>())];
    for (const auto& l : j["labels"]) {
      if (l.value("label", json()).is_null()) continue;  // not drawn: nothing to read
      DrawnLabel d;
      d.token = l.value("token", "");
      const std::string text_ = l.value("text", "");
      if (text_.size() > d.token.size() + 1 && text_.compare(0, d.token.size() + 1, d.token + " ") == 0) {
        d.distance = text_.substr(d.token.size() + 1);
        d.d = std::atof(d.distance.c_str());
      }
      labels.push_back(std::move(d));
    }
  }
  return out;
}

std::vector<PromptView> read_prompts(std::string_view text, const std::map<std::string, std::vector<DrawnLabel>>& views) {
  std::vector<InputProblem> problems;
  const auto rows = parse_jsonl(text, "cdqa_eval/prompts.jsonl", problems);
  if (!problems.empty()) throw InputError(problems);
  std::vector<PromptView> out;
  out.reserve(rows.size());
  for (const auto& r : rows) {
    const json& j = r.value;
    PromptView p;
    p.sample_id = j.value("sample_id", "");
    p.condition = j.value("condition", "");
    if (p.sample_id.empty() || !parse_condition(p.condition) || !j.contains("catalog") || !j.contains("tasks"))
      throw InputError({{"cdqa_eval/prompts.jsonl", r.line, "sample_id/condition/catalog/tasks",
                         "a prompt row with a sample id, one of the four conditions, a catalog and tasks"}});
    for (const auto& c : j["catalog"]) {
      CatalogObject o;
      o.token = c.value("token", "");
      if (c.contains("position") && c["position"].is_array() && c["position"].size() == 2) {
        o.x = c["position"][0].get<double>();
        o.y = c["position"][1].get<double>();
      }
      o.d = c.value("distance_m", 0.0);
      p.catalog.push_back(std::move(o));
    }
    for (const auto& t : j["tasks"]) {
      const std::string id = t.value("id", "");
      if (t.contains("options"))
        for (const auto& o : t["options"]) p.options[id].push_back(option_text(o.get<std::string>()));
      if (id == "ego_view_prediction") p.o_e = token_in(t.value("question", ""), p.catalog);
      if (id == "roadside_view_prediction") p.o_r = token_in(t.value("question", ""), p.catalog);
      add_question_tokens(t.value("question", ""), p);
    }
    if (const auto im = j.find("images"); im != j.end() && im->is_array())
      for (const auto& x : *im)
        if (x.is_string()) p.images.push_back(x.get<std::string>());
    for (size_t i = 1; i < p.images.size(); ++i)
      if (const auto v = views.find(file_name(p.images[i])); v != views.end())
        p.later_labels.insert(p.later_labels.end(), v->second.begin(), v->second.end());
    out.push_back(std::move(p));
  }
  return out;
}

std::string distance_text(double d) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f m", d);
  return buf;
}

using AnswerFn = std::function<json(const PromptView&)>;
// Which strategy a rule belongs to; every strategy may also answer with a constant.
enum class Kind { Constant, Heuristic, QuestionTokens, LabelReader };
struct Rule {
  std::string task, name;
  AnswerFn answer;
  Kind kind = Kind::Heuristic;
};

struct Strategy {
  Kind kind;
  const char* name;
  bool text_only;
};
constexpr std::array<Strategy, 4> kStrategies = {{
    {Kind::Constant, "best_constant", true},
    {Kind::Heuristic, "catalog_heuristic", true},
    {Kind::QuestionTokens, "question_tokens", true},
    {Kind::LabelReader, "label_reader", false},
}};

// Closer / Farther / Roughly the same from where an object is printed.
json relative_rule(const CatalogObject* o, int variant) {
  if (!o) return "Unable to determine";
  switch (variant) {
    case 0: return o->y > 0 ? "Closer" : "Farther";                                  // ahead: approaching
    case 1: return std::abs(o->x) < 3.5 && o->y > 0 ? "Closer" : "Farther";        // in the ego's lane
    case 2: return o->d > 40 ? "Roughly the same" : (o->y > 0 ? "Closer" : "Farther");  // far: little change
    default: return o->y > 0 ? "Farther" : "Closer";                                // moving away ahead
  }
}

std::vector<Rule> rules_for(const std::vector<PromptView>& prompts) {
  std::vector<Rule> rules;
  // Constants: every option seen in the prompts, [] and N/A.
  std::map<std::string, std::vector<std::string>> opts;
  for (const auto& p : prompts)
    for (const auto& [task, o] : p.options)
      for (const auto& x : o)
        if (std::find(opts[task].begin(), opts[task].end(), x) == opts[task].end()) opts[task].push_back(x);
  for (const auto& [task, o] : opts)
    for (const auto& x : o)
      rules.push_back({task, "constant " + x, [x](const PromptView&) { return json(x); }, Kind::Constant});
  rules.push_back({"roadside_only_objects", "constant []", [](const PromptView&) { return json::array(); }, Kind::Constant});
  rules.push_back({"nearest_roadside_distance", "constant N/A", [](const PromptView&) { return json("N/A"); }, Kind::Constant});

  // rules-v3 "question_tokens": the questions name O_r, which the catalog does not list.
  rules.push_back({"roadside_only_objects", "tokens the questions name outside the catalog", [](const PromptView& p) {
                     return json(p.question_tokens);
                   }, Kind::QuestionTokens});
  // rules-v3 "label_reader": a perfect reader of the labels drawn (the drawing's record, not OCR).
  auto unlisted = [](const PromptView& p) {
    std::vector<const DrawnLabel*> out;
    for (const auto& l : p.later_labels)
      if (!listed(p.catalog, l.token) &&
          std::none_of(out.begin(), out.end(), [&](const DrawnLabel* x) { return x->token == l.token; }))
        out.push_back(&l);
    return out;
  };
  rules.push_back({"roadside_only_objects", "tokens on a later image absent from the catalog", [=](const PromptView& p) {
                     json l = json::array();
                     for (const DrawnLabel* d : unlisted(p)) l.push_back(d->token);
                     return l;
                   }, Kind::LabelReader});
  rules.push_back({"nearest_roadside_distance", "smallest label distance of those tokens", [=](const PromptView& p) {
                     const DrawnLabel* best = nullptr;
                     for (const DrawnLabel* d : unlisted(p))
                       if (!d->distance.empty() && (!best || d->d < best->d)) best = d;
                     return json(best ? best->distance : "N/A");
                   }, Kind::LabelReader});

  // Catalog heuristics.
  const char* rel_names[] = {"ahead -> Closer", "in lane ahead -> Closer", "far -> same, ahead -> Closer",
                             "ahead -> Farther"};
  for (int v = 0; v < 4; ++v) {
    rules.push_back({"ego_view_prediction", std::string("O_e ") + rel_names[v],
                     [v](const PromptView& p) { return relative_rule(p.o_e, v); }});
    rules.push_back({"roadside_view_prediction", std::string("O_r ") + rel_names[v],
                     [v](const PromptView& p) { return relative_rule(p.o_r, v); }});
  }
  auto in_lane_ahead = [](const PromptView& p, double max_y) {
    for (const auto& o : p.catalog)
      if (std::abs(o.x) < 2.0 && o.y > 0 && o.y < max_y) return true;
    return false;
  };
  rules.push_back({"maneuver_qa", "object in lane within 15 m -> Slow down", [=](const PromptView& p) {
                     return json(in_lane_ahead(p, 15) ? "Slow down" : "Maintain current speed");
                   }});
  rules.push_back({"maneuver_qa", "object in lane within 8 m -> Brake firmly", [=](const PromptView& p) {
                     return json(in_lane_ahead(p, 8) ? "Brake firmly" : "Maintain current speed");
                   }});
  auto tokens = [](const PromptView& p, auto&& keep) {
    json l = json::array();
    for (const auto& o : p.catalog)
      if (keep(o)) l.push_back(o.token);
    return l;
  };
  rules.push_back({"roadside_only_objects", "[O_r]", [](const PromptView& p) {
                     return p.o_r ? json::array({p.o_r->token}) : json::array();
                   }});
  rules.push_back({"roadside_only_objects", "every token but O_e", [=](const PromptView& p) {
                     return tokens(p, [&](const CatalogObject& o) { return !p.o_e || o.token != p.o_e->token; });
                   }});
  rules.push_back({"roadside_only_objects", "tokens farther than O_e", [=](const PromptView& p) {
                     return tokens(p, [&](const CatalogObject& o) { return p.o_e && o.d > p.o_e->d; });
                   }});
  rules.push_back({"roadside_only_objects", "[O_r] and tokens beyond 80 m", [=](const PromptView& p) {
                     return tokens(p, [&](const CatalogObject& o) { return (p.o_r && o.token == p.o_r->token) || o.d > 80; });
                   }});
  rules.push_back({"nearest_roadside_distance", "distance of O_r", [](const PromptView& p) {
                     return json(p.o_r ? distance_text(p.o_r->d) : "N/A");
                   }});
  rules.push_back({"nearest_roadside_distance", "nearest token other than O_e", [](const PromptView& p) {
                     for (const auto& o : p.catalog)
                       if (!p.o_e || o.token != p.o_e->token) return json(distance_text(o.d));
                     return json("N/A");
                   }});
  // rules-v2 never asks about the nearest roadside-only object when there are two candidates:
  // the answer is then some object nearer than O_r.
  rules.push_back({"nearest_roadside_distance", "nearest token nearer than O_r, not O_e", [](const PromptView& p) {
                     if (!p.o_r) return json("N/A");
                     for (const auto& o : p.catalog)
                       if (o.d < p.o_r->d && (!p.o_e || o.token != p.o_e->token)) return json(distance_text(o.d));
                     return json(distance_text(p.o_r->d));
                   }});
  rules.push_back({"nearest_roadside_distance", "token just nearer than O_r, not O_e", [](const PromptView& p) {
                     if (!p.o_r) return json("N/A");
                     const CatalogObject* best = nullptr;
                     for (const auto& o : p.catalog)
                       if (o.d < p.o_r->d && (!p.o_e || o.token != p.o_e->token)) best = &o;
                     return json(distance_text(best ? best->d : p.o_r->d));
                   }});
  rules.push_back({"nearest_roadside_distance", "nearest token", [](const PromptView& p) {
                     return json(p.catalog.empty() ? "N/A" : distance_text(p.catalog.front().d));
                   }});
  // The ego side labels only what its camera sees, so a catalog position outside the camera's
  // field of view (or beyond its labelling range) can only be a roadside-only object. The
  // half-angle and range are swept, and the best is kept, as for every other rule.
  for (const double half_deg : {15.0, 20.0, 22.5, 25.0, 27.5, 30.0, 35.0, 45.0, 60.0}) {
    for (const double range : {80.0, 100.0, 120.0}) {
      auto outside = [half_deg, range](const CatalogObject& o) {
        constexpr double kDegPerRad = 57.29577951308232;
        return std::abs(std::atan2(o.x, o.y)) * kDegPerRad > half_deg || o.d > range;
      };
      char name[96];
      std::snprintf(name, sizeof name, "outside a %.1f deg field of view or beyond %.0f m", half_deg, range);
      rules.push_back({"roadside_only_objects", std::string("tokens ") + name, [=](const PromptView& p) {
                         return tokens(p, outside);
                       }});
      rules.push_back({"roadside_only_objects", std::string("[O_r] and tokens ") + name, [=](const PromptView& p) {
                         return tokens(p, [&](const CatalogObject& o) {
                           return (p.o_r && o.token == p.o_r->token) || outside(o);
                         });
                       }});
      rules.push_back({"nearest_roadside_distance", std::string("nearest token ") + name, [=](const PromptView& p) {
                         for (const auto& o : p.catalog)
                           if (outside(o) || (p.o_r && o.token == p.o_r->token)) return json(distance_text(o.d));
                         return json("N/A");
                       }});
    }
  }
  rules.push_back({"roadside_constraint", "O_r in the ego's lane ahead -> Yes", [](const PromptView& p) {
                     return json(p.o_r && std::abs(p.o_r->x) < 3.5 && p.o_r->y > -2 ? "Yes" : "No");
                   }});
  rules.push_back({"roadside_constraint", "O_r within 30 m -> Yes", [](const PromptView& p) {
                     return json(p.o_r && p.o_r->d <= 30 ? "Yes" : "No");
                   }});
  rules.push_back({"evidence_tier", "tier from O_r's distance", [](const PromptView& p) {
                     if (!p.o_r) return json("Low");
                     if (p.o_r->d <= 30 && p.o_r->y >= -5) return json("High");
                     return json(p.o_r->d <= 60 ? "Medium" : "Low");
                   }});
  return rules;
}

std::vector<std::string_view> all_tasks() {
  std::vector<std::string_view> t(kCdqaObjectiveTasks.begin(), kCdqaObjectiveTasks.end());
  t.insert(t.end(), kCdqaDiagnosticTasks.begin(), kCdqaDiagnosticTasks.end());
  return t;
}

double pct(const TaskScore& s) { return s.n ? 100.0 * s.correct / s.n : 0.0; }

std::string whole_number(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.0f", v);
  return b;
}

}  // namespace

BaselineReport text_only_baselines(std::string_view prompts_jsonl, std::string_view references_jsonl,
                                   std::string_view views_jsonl, const BaselineTargets& targets) {
  BaselineReport rep;
  rep.targets = targets;
  const auto prompts = read_prompts(prompts_jsonl, read_views(views_jsonl));
  const CdqaReferenceFile refs = parse_cdqa_references(references_jsonl, "cdqa_eval/references.jsonl");
  if (!refs.problems.empty()) throw InputError(refs.problems);
  const auto rules = rules_for(prompts);
  CdqaOptions opts;
  opts.split = "";

  // score[rule][condition] = that rule's TaskScore on its task.
  std::vector<std::map<std::string, TaskScore>> score(rules.size());
  std::vector<std::string> conditions;
  for (size_t i = 0; i < rules.size(); ++i) {
    std::vector<CdqaPrediction> preds;
    preds.reserve(prompts.size());
    for (const auto& p : prompts) preds.push_back({p.sample_id, p.condition, rules[i].task, rules[i].answer(p), false, 0});
    const CdqaReport r = score_cdqa(refs.rows, preds, opts);
    if (i == 0) {
      rep.eligible = r.eligible;
      for (const auto& cs : r.conditions) conditions.push_back(cs.condition);
    }
    for (const auto& cs : r.conditions) {
      const auto& m = is_objective_task(rules[i].task) ? cs.objective : cs.diagnostics;
      score[i][cs.condition] = m.at(rules[i].task);
    }
  }
  for (size_t i = 0; i < rules.size(); ++i)
    if (!conditions.empty() && rules[i].kind != Kind::LabelReader)
      rep.per_rule_pct[rules[i].task][rules[i].name] = pct(score[i].at(conditions.front()));

  std::map<std::string, double> constant_overall;
  for (const Strategy& st : kStrategies) {
    for (const auto& cond : conditions) {
      BaselineRow row;
      row.strategy = st.name;
      row.condition = cond;
      int correct = 0, n = 0;
      for (auto task : all_tasks()) {
        const TaskScore* best = nullptr;
        const Rule* best_rule = nullptr;
        for (size_t i = 0; i < rules.size(); ++i) {
          if (rules[i].task != task || (rules[i].kind != Kind::Constant && rules[i].kind != st.kind)) continue;
          const TaskScore& s = score[i].at(cond);
          if (!best || s.correct > best->correct) best = &s, best_rule = &rules[i];
        }
        if (!best || best->n == 0) continue;
        row.task_pct[std::string(task)] = pct(*best);
        row.chosen[std::string(task)] = best_rule->name;
        if (is_objective_task(task)) correct += best->correct, n += best->n;
      }
      row.overall_pct = n ? 100.0 * correct / n : 0.0;
      if (st.kind == Kind::Constant) constant_overall[cond] = row.overall_pct;
      rep.rows.push_back(std::move(row));
    }
  }

  // The three targets, each with its figure and the strategy that comes closest to missing it.
  auto roadside_task = [](const std::string& t) { return t == "roadside_only_objects" || t == "nearest_roadside_distance"; };
  auto check = [](const char* id, std::string says, double limit) {
    TargetCheck c;
    c.id = id;
    c.says = std::move(says);
    c.limit = limit;
    return c;
  };
  const std::string road_pct = whole_number(targets.max_roadside_task_pct) + " % on both roadside tasks";
  TargetCheck text = check("text_only_roadside",
                           "every text-only strategy (and each of its rules) <= " + road_pct + ", in every condition",
                           targets.max_roadside_task_pct);
  TargetCheck low = check("label_reader_controls", "label_reader <= " + road_pct + " under ego_only, blank, shuffled",
                          targets.max_roadside_task_pct);
  TargetCheck high = check("label_reader_valid",
                           "label_reader >= " + whole_number(targets.min_label_reader_valid_pct) +
                               " % on both roadside tasks under valid",
                           targets.min_label_reader_valid_pct);
  TargetCheck gain = check("overall_gain_absent",
                           "no text-only strategy's Overall more than " +
                               whole_number(targets.max_overall_gain_absent_pp) +
                               " points above best_constant's under ego_only and blank",
                           targets.max_overall_gain_absent_pp);
  high.figure = 100.0;
  auto worse = [](TargetCheck& c, double figure, const std::string& strategy, const std::string& cond,
                  const std::string& task, bool upper) {
    if (c.strategy.empty() || (upper ? figure > c.figure : figure < c.figure))
      c.figure = figure, c.strategy = strategy, c.condition = cond, c.task = task;
  };
  for (const auto& row : rep.rows) {
    const bool reader = row.strategy == std::string("label_reader");
    for (const auto& [task, v] : row.task_pct) {
      if (!roadside_task(task)) continue;
      if (!reader) worse(text, v, row.strategy, row.condition, task, true);
      else if (row.condition == "valid") worse(high, v, row.strategy, row.condition, task, false);
      else worse(low, v, row.strategy, row.condition, task, true);
    }
    if (!reader && (row.condition == "ego_only" || row.condition == "blank"))
      worse(gain, row.overall_pct - constant_overall[row.condition], row.strategy, row.condition, "Overall", true);
  }
  for (size_t i = 0; i < rules.size(); ++i)  // and every text-only rule on its own (a strategy's name wins a tie)
    if (roadside_task(rules[i].task) && rules[i].kind != Kind::LabelReader)
      for (const auto& [cond, sc] : score[i]) worse(text, pct(sc), "rule: " + rules[i].name, cond, rules[i].task, true);
  text.met = text.figure <= text.limit;
  low.met = low.figure <= low.limit;
  high.met = !high.strategy.empty() && high.figure >= high.limit;
  gain.met = gain.figure <= gain.limit;
  rep.max_roadside_task_pct = text.figure;
  rep.max_overall_gain_absent_pp = gain.figure;
  rep.label_reader_valid_min_pct = high.strategy.empty() ? 0.0 : high.figure;
  rep.label_reader_control_max_pct = low.figure;
  rep.checks = {text, high, low, gain};
  rep.passed = std::all_of(rep.checks.begin(), rep.checks.end(), [](const TargetCheck& c) { return c.met; });
  return rep;
}

json to_json(const BaselineReport& r) {
  auto r3 = [](double v) { return std::round(v * 1000.0) / 1000.0; };
  json rows = json::array();
  for (const auto& row : r.rows) {
    json t = json::object();
    for (const auto& [k, v] : row.task_pct) t[k] = r3(v);
    rows.push_back({{"strategy", row.strategy},
                    {"condition", row.condition},
                    {"task_pct", t},
                    {"chosen", row.chosen},
                    {"overall_pct", r3(row.overall_pct)}});
  }
  json checks = json::array();
  for (const auto& c : r.checks)
    checks.push_back({{"target", c.id}, {"says", c.says}, {"limit", c.limit}, {"figure", r3(c.figure)},
                      {"closest_strategy", c.strategy}, {"condition", c.condition}, {"task", c.task}, {"met", c.met}});
  json per = json::object();
  for (const auto& [task, m] : r.per_rule_pct)
    for (const auto& [name, v] : m) per[task][name] = r3(v);
  return {{"what", "text-only strategies (prompt text and catalog, never an image) and label_reader (a perfect "
                   "reader of the labels drawn on the images a condition shows, from cdqa_eval/views.jsonl), scored "
                   "with the release's CDQA scorer; every strategy picks per task and condition the best of its "
                   "rules and the constants on the references themselves"},
          {"rows", rows},
          {"per_rule_pct", per},
          {"eligible", r.eligible},
          {"targets",
           {{"max_roadside_task_pct", r.targets.max_roadside_task_pct},
            {"max_overall_gain_absent_pp", r.targets.max_overall_gain_absent_pp}}},
          {"max_roadside_task_pct", r3(r.max_roadside_task_pct)},
          {"max_overall_gain_absent_pp", r3(r.max_overall_gain_absent_pp)},
          {"label_reader_valid_min_pct", r3(r.label_reader_valid_min_pct)},
          {"label_reader_control_max_pct", r3(r.label_reader_control_max_pct)},
          {"checks", checks},
          {"passed", r.passed}};
}

std::string format_baselines_markdown(const BaselineReport& r) {
  auto cell = [](double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.1f", v);
    return std::string(b);
  };
  std::string md =
      "Validity report (accuracy %, eligible items): the text-only strategies never see an image; label_reader "
      "reads the labels drawn on the images each condition shows\n\n| strategy | condition |";
  const auto tasks = all_tasks();
  for (auto t : tasks) md += " " + std::string(t) + " |";
  md += " Overall |\n|---|---|";
  for (size_t i = 0; i <= tasks.size(); ++i) md += "---|";
  md += "\n";
  for (const auto& row : r.rows) {
    md += "| " + row.strategy + " | " + row.condition + " |";
    for (auto t : tasks) {
      auto it = row.task_pct.find(std::string(t));
      md += " " + (it == row.task_pct.end() ? std::string("-") : cell(it->second)) + " |";
    }
    md += " " + cell(row.overall_pct) + " |\n";
  }
  md += "\n";
  for (const auto& c : r.checks)
    md += std::string(c.met ? "met" : "NOT met") + ": " + c.says + ": " + cell(c.figure) + " (" + c.strategy + ", " +
          c.condition + ", " + c.task + ")\n";
  md += std::string("Targets: ") + (r.passed ? "met" : "NOT met") + "\n";
  return md;
}

}  // namespace covlm::eval
