#include "eval/cdqa_eval.h"

#include <algorithm>
#include <cstdio>
#include <unordered_map>

namespace covlm::eval {
namespace {

using json = nlohmann::json;

constexpr int kJsonDecimals = 3;

std::string join(const auto& items, std::string_view sep) {
  std::string s;
  for (const auto& i : items) {
    if (!s.empty()) s += sep;
    s += i;
  }
  return s;
}

std::string_view expected_kind(std::string_view task) {
  return is_objective_task(task) ? "objective" : "diagnostic";
}

std::string all_tasks_text() {
  std::vector<std::string> t(kCdqaObjectiveTasks.begin(), kCdqaObjectiveTasks.end());
  t.insert(t.end(), kCdqaDiagnosticTasks.begin(), kCdqaDiagnosticTasks.end());
  return "one of " + join(t, ", ");
}
std::string all_conditions_text() {
  std::vector<std::string> c(kConditions.begin(), kConditions.end());
  return "one of " + join(c, ", ");
}

std::string form_text(AnswerForm f) {
  switch (f) {
    case AnswerForm::Option: return "one of the row's options (letter or text)";
    case AnswerForm::TokenList: return "a list of object tokens (possibly empty)";
    case AnswerForm::Distance: return "a distance in metres or N/A";
  }
  return "";
}

std::optional<std::string> normalize_with(AnswerForm form, const std::vector<ParsedOption>& options,
                                          const json& answer) {
  switch (form) {
    case AnswerForm::Option: return normalize_option_answer(answer, options);
    case AnswerForm::TokenList: return normalize_token_list(answer);
    case AnswerForm::Distance: return normalize_distance(answer);
  }
  return std::nullopt;
}

// Field readers that record a problem instead of throwing, so one pass lists every problem.
struct RowReader {
  const std::string& file;
  const JsonlRow& row;
  std::vector<InputProblem>& problems;
  bool ok = true;

  void fail(const std::string& field, const std::string& expected) {
    problems.push_back({file, row.line, field, expected});
    ok = false;
  }
  std::string required_string(const char* key) {
    auto it = row.value.find(key);
    if (it == row.value.end() || !it->is_string() || it->get_ref<const std::string&>().empty()) {
      fail(key, "a non-empty string");
      return {};
    }
    return it->get<std::string>();
  }
  std::string optional_string(const char* key) {
    auto it = row.value.find(key);
    if (it == row.value.end() || it->is_null()) return {};
    if (!it->is_string()) {
      fail(key, "a string");
      return {};
    }
    return it->get<std::string>();
  }
};

std::string split_of(const std::string& sample_id) {
  const size_t u = sample_id.find('_');
  return u == std::string::npos ? std::string() : sample_id.substr(0, u);
}

const json& unwrap_answer(const json& v) {
  if (v.is_object()) {
    auto it = v.find("answer");
    if (it != v.end()) return *it;
  }
  return v;
}

// Expands {task: answer, ...} into per-task predictions; returns the keys that are no task.
int expand_answers(const json& answers, const std::string& sample_id, const std::string& condition,
                   int line, std::vector<CdqaPrediction>& out) {
  int ignored = 0;
  for (const auto& [k, v] : answers.items()) {
    std::string task = normalize_key(k);
    if (!cdqa_answer_form(task)) {
      ++ignored;
      continue;
    }
    out.push_back({sample_id, condition, std::move(task), unwrap_answer(v), false, line});
  }
  return ignored;
}

bool has_task_key(const json& o) {
  for (const auto& [k, v] : o.items())
    if (cdqa_answer_form(normalize_key(k))) return true;
  return false;
}

struct Counted {
  const CdqaReference* ref;
  std::string key;  // the normalised reference answer
  AnswerForm form;
  std::vector<ParsedOption> options;
};

void add(TaskScore& into, const TaskScore& s) {
  into.correct += s.correct;
  into.n += s.n;
  into.missing += s.missing;
  into.unparseable += s.unparseable;
}

json score_json(const TaskScore& s) {
  json j = {{"correct", s.correct}, {"n", s.n}, {"missing", s.missing}, {"unparseable", s.unparseable}};
  const auto a = s.acc_pct();
  j["acc_pct"] = a ? json(round_fixed(*a, kJsonDecimals)) : json(nullptr);
  return j;
}

std::string pct_cell(const std::optional<double>& v) {
  if (!v) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", round_fixed(*v, 1));
  return buf;
}
std::string signed_cell(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%+.1f", round_fixed(v, 1));
  return buf;
}

const char* task_title(std::string_view id) {
  if (id == "ego_view_prediction") return "Ego-view prediction";
  if (id == "roadside_view_prediction") return "Roadside-view prediction";
  if (id == "maneuver_qa") return "Maneuver QA";
  if (id == "roadside_only_objects") return "Roadside-only objects";
  if (id == "nearest_roadside_distance") return "Nearest roadside distance";
  if (id == "roadside_constraint") return "Roadside constraint";
  if (id == "evidence_tier") return "Evidence tier";
  if (id == "overall") return "Overall";
  if (id == "prediction") return "Prediction";
  if (id == "v2x_evidence") return "V2X evidence";
  if (id == "objective_excluding_maneuver_qa") return "Objective excl. maneuver QA";
  return "?";
}

}  // namespace

std::optional<AnswerForm> cdqa_answer_form(std::string_view task) {
  if (task == "ego_view_prediction" || task == "roadside_view_prediction" || task == "maneuver_qa" ||
      task == "roadside_constraint" || task == "evidence_tier")
    return AnswerForm::Option;
  if (task == "roadside_only_objects") return AnswerForm::TokenList;
  if (task == "nearest_roadside_distance") return AnswerForm::Distance;
  return std::nullopt;
}

bool is_objective_task(std::string_view task) {
  return std::find(kCdqaObjectiveTasks.begin(), kCdqaObjectiveTasks.end(), task) !=
         kCdqaObjectiveTasks.end();
}

const std::vector<TaskGroup>& cdqa_task_groups() {
  static const std::vector<TaskGroup> groups = {
      {"overall", {kCdqaObjectiveTasks.begin(), kCdqaObjectiveTasks.end()}},
      {"prediction", {"ego_view_prediction", "roadside_view_prediction"}},
      {"maneuver_qa", {"maneuver_qa"}},
      {"v2x_evidence", {"roadside_only_objects", "nearest_roadside_distance"}},
      {"objective_excluding_maneuver_qa",
       {"ego_view_prediction", "roadside_view_prediction", "roadside_only_objects",
        "nearest_roadside_distance"}},
  };
  return groups;
}

std::optional<double> TaskScore::acc_pct() const {
  if (n == 0) return std::nullopt;
  return 100.0 * correct / n;
}

std::optional<std::string> normalize_cdqa_answer(const CdqaReference& ref, const json& answer) {
  const auto form = cdqa_answer_form(ref.task);
  if (!form) return std::nullopt;
  return normalize_with(*form, parse_options(ref.options), answer);
}

CdqaReferenceFile parse_cdqa_references(std::string_view jsonl, const std::string& file) {
  CdqaReferenceFile out;
  for (const auto& row : parse_jsonl(jsonl, file, out.problems)) {
    RowReader r{file, row, out.problems};
    CdqaReference ref;
    ref.line = row.line;
    ref.sample_id = r.required_string("sample_id");
    ref.split = r.optional_string("split");
    if (ref.split.empty()) ref.split = split_of(ref.sample_id);  // the public code's default
    ref.task = r.required_string("task");
    if (!ref.task.empty() && !cdqa_answer_form(ref.task)) r.fail("task", all_tasks_text());
    ref.kind = r.optional_string("kind");
    if (r.ok && !ref.kind.empty() && ref.kind != expected_kind(ref.task))
      r.fail("kind", "\"" + std::string(expected_kind(ref.task)) + "\" for task " + ref.task);
    ref.template_id = r.optional_string("template_id");
    ref.exclusion_reason = r.optional_string("exclusion_reason");
    if (auto it = row.value.find("eligible"); it != row.value.end()) {
      if (it->is_boolean()) ref.eligible = it->get<bool>();
      else r.fail("eligible", "true or false");
    }
    if (auto it = row.value.find("options"); it != row.value.end() && !it->is_null()) {
      bool strings = it->is_array();
      if (strings)
        for (const auto& o : *it) strings = strings && o.is_string();
      if (strings) ref.options = it->get<std::vector<std::string>>();
      else r.fail("options", "a list of strings");
    }
    if (auto it = row.value.find("answer"); it != row.value.end()) ref.answer = *it;
    else r.fail("answer", "the reference answer");
    if (r.ok && ref.eligible && !normalize_cdqa_answer(ref, ref.answer))
      r.fail("answer", form_text(*cdqa_answer_form(ref.task)));
    if (r.ok) out.rows.push_back(std::move(ref));
  }
  return out;
}

CdqaReferenceFile read_cdqa_references(const std::filesystem::path& path) {
  return parse_cdqa_references(read_text_file(path), path.string());
}

CdqaPredictionFile parse_cdqa_predictions(std::string_view jsonl, const std::string& file) {
  CdqaPredictionFile out;
  for (const auto& row : parse_jsonl(jsonl, file, out.problems)) {
    RowReader r{file, row, out.problems};
    const std::string sample_id = r.required_string("sample_id");
    std::string condition = r.required_string("condition");
    if (!condition.empty()) {
      if (auto c = normalize_condition(condition)) condition = *c;
      else r.fail("condition", all_conditions_text());
    }
    const json& v = row.value;
    if (auto t = v.find("task"); t != v.end()) {
      std::string task = t->is_string() ? normalize_key(t->get_ref<const std::string&>()) : "";
      if (!cdqa_answer_form(task)) r.fail("task", all_tasks_text());
      auto a = v.find("answer");
      if (a == v.end()) r.fail("answer", "the model's answer (null if none)");
      if (r.ok) out.rows.push_back({sample_id, condition, task, unwrap_answer(*a), false, row.line});
    } else if (auto a = v.find("answers"); a != v.end()) {
      if (!a->is_object()) r.fail("answers", "an object mapping task ids to answers");
      if (r.ok) out.ignored_answer_fields += expand_answers(*a, sample_id, condition, row.line, out.rows);
    } else {
      auto raw = v.find("response");
      if (raw == v.end()) raw = v.find("text");
      if (raw == v.end()) {
        r.fail("", "a row with task+answer, answers, or response (raw model text)");
        continue;
      }
      if (!raw->is_string()) r.fail(raw.key(), "a string (the raw model text)");
      if (!r.ok) continue;
      if (auto obj = extract_json_object(raw->get_ref<const std::string&>(), has_task_key)) {
        out.ignored_answer_fields += expand_answers(*obj, sample_id, condition, row.line, out.rows);
      } else {
        auto add_all = [&](const auto& tasks) {
          for (auto task : tasks)
            out.rows.push_back({sample_id, condition, std::string(task), json(nullptr), true, row.line});
        };
        add_all(kCdqaObjectiveTasks);
        add_all(kCdqaDiagnosticTasks);
      }
    }
  }
  return out;
}

CdqaPredictionFile read_cdqa_predictions(const std::filesystem::path& path) {
  return parse_cdqa_predictions(read_text_file(path), path.string());
}

CdqaReport score_cdqa(const std::vector<CdqaReference>& references,
                      const std::vector<CdqaPrediction>& predictions, const CdqaOptions& options) {
  std::vector<InputProblem> problems;
  const auto sep = [](const std::string& a, const std::string& b) { return a + '\x1f' + b; };

  // References of the split, keyed (sample_id, task).
  std::vector<Counted> refs;
  std::unordered_map<std::string, size_t> ref_at;
  for (const auto& r : references) {
    if (!options.split.empty() && r.split != options.split) continue;
    const auto form = cdqa_answer_form(r.task);
    if (!form) {
      problems.push_back({options.references_label, r.line, "task", all_tasks_text()});
      continue;
    }
    auto [it, fresh] = ref_at.emplace(sep(r.sample_id, r.task), refs.size());
    if (!fresh) {
      problems.push_back({options.references_label, r.line, "task",
                          "one reference per (sample_id, task); line " +
                              std::to_string(refs[it->second].ref->line) + " has the same (" +
                              r.sample_id + ", " + r.task + ")"});
      continue;
    }
    Counted c{&r, "", *form, parse_options(r.options)};
    if (r.eligible) {
      auto key = normalize_with(c.form, c.options, r.answer);
      if (!key) problems.push_back({options.references_label, r.line, "answer", form_text(c.form)});
      else c.key = *key;
    }
    refs.push_back(std::move(c));
  }

  // Predictions keyed (sample_id, condition, task); a second answer for a key is an error, not a
  // silent overwrite, because which one a model "meant" is unknowable.
  std::unordered_map<std::string, const CdqaPrediction*> pred_at;
  pred_at.reserve(predictions.size());
  std::map<std::string, int> rows_per_condition;
  for (const auto& p : predictions) {
    const auto cond = normalize_condition(p.condition);
    if (!cond) {
      problems.push_back({options.predictions_label, p.line, "condition", all_conditions_text()});
      continue;
    }
    if (!cdqa_answer_form(p.task)) {
      problems.push_back({options.predictions_label, p.line, "task", all_tasks_text()});
      continue;
    }
    auto [it, fresh] = pred_at.emplace(sep(sep(p.sample_id, *cond), p.task), &p);
    if (!fresh) {
      problems.push_back({options.predictions_label, p.line, "task",
                          "one answer per (sample_id, condition, task); line " +
                              std::to_string(it->second->line) + " also answers (" + p.sample_id +
                              ", " + *cond + ", " + p.task + ")"});
      continue;
    }
    ++rows_per_condition[*cond];
  }

  CdqaReport report;
  report.split = options.split;
  for (const auto& c : refs)
    if (c.ref->eligible) ++report.eligible[c.ref->task];
  int eligible_objective = 0;
  for (auto t : kCdqaObjectiveTasks) eligible_objective += report.eligible[std::string(t)];
  for (auto t : kCdqaDiagnosticTasks) report.eligible.try_emplace(std::string(t), 0);
  if (eligible_objective == 0)
    problems.push_back({options.references_label, 0, "eligible",
                        "at least one eligible objective reference in split \"" + options.split + "\""});
  if (!problems.empty()) throw InputError(std::move(problems));

  for (auto cond_view : kConditions) {
    const std::string cond(cond_view);
    auto rows = rows_per_condition.find(cond);
    if (rows == rows_per_condition.end()) {
      report.conditions_without_predictions.push_back(cond);
      continue;
    }
    CdqaConditionScores cs;
    cs.condition = cond;
    cs.predictions = rows->second;
    for (auto t : kCdqaObjectiveTasks) cs.objective[std::string(t)];
    for (auto t : kCdqaDiagnosticTasks) cs.diagnostics[std::string(t)];
    int matched_eligible = 0;
    for (const auto& c : refs) {
      if (!c.ref->eligible) continue;
      TaskScore& s = is_objective_task(c.ref->task) ? cs.objective[c.ref->task] : cs.diagnostics[c.ref->task];
      ++s.n;
      auto it = pred_at.find(sep(sep(c.ref->sample_id, cond), c.ref->task));
      if (it == pred_at.end()) {
        ++s.missing;
        continue;
      }
      ++matched_eligible;
      const CdqaPrediction& p = *it->second;
      const auto key = p.response_unparseable ? std::nullopt : normalize_with(c.form, c.options, p.answer);
      if (!key) ++s.unparseable;
      else if (*key == c.key) ++s.correct;
    }
    // Whatever was not matched to an eligible reference is ineligible or has no reference.
    int ineligible = 0;
    for (const auto& c : refs)
      if (!c.ref->eligible && pred_at.count(sep(sep(c.ref->sample_id, cond), c.ref->task))) ++ineligible;
    cs.ignored_ineligible = ineligible;
    cs.extra_predictions = cs.predictions - matched_eligible - ineligible;
    for (const auto& g : cdqa_task_groups()) {
      TaskScore& gs = cs.groups[std::string(g.id)];
      for (auto t : g.tasks) add(gs, cs.objective[std::string(t)]);
    }
    report.conditions.push_back(std::move(cs));
  }

  const auto find_cond = [&](std::string_view c) -> const CdqaConditionScores* {
    for (const auto& cs : report.conditions)
      if (cs.condition == c) return &cs;
    return nullptr;
  };
  const CdqaConditionScores* valid = find_cond("valid");
  const CdqaConditionScores* shuffled = find_cond("shuffled");
  std::vector<const CdqaConditionScores*> absent;
  for (auto c : {"ego_only", "blank"})  // ego_only first: it wins a tie
    if (auto* cs = find_cond(c)) absent.push_back(cs);
  if (valid && !absent.empty()) {
    for (const auto& g : cdqa_task_groups()) {
      const std::string gid(g.id);
      const TaskScore& v = valid->groups.at(gid);
      if (v.n == 0) continue;
      BestAbsent b;
      b.group = gid;
      const CdqaConditionScores* best = nullptr;
      for (auto* cs : absent) {
        b.compared.push_back(cs->condition);
        const TaskScore& s = cs->groups.at(gid);
        if (!best) {
          best = cs;
          continue;
        }
        const TaskScore& bs = best->groups.at(gid);
        // Exact comparison of correct/n without rounding.
        const int64_t lhs = int64_t{s.correct} * bs.n, rhs = int64_t{bs.correct} * s.n;
        if (lhs > rhs) {
          best = cs;
          b.tie = false;
        } else if (lhs == rhs) {
          b.tie = true;
        }
      }
      b.condition = best->condition;
      b.valid_pct = *v.acc_pct();
      b.best_absent_pct = *best->groups.at(gid).acc_pct();
      b.delta_pp = b.valid_pct - b.best_absent_pct;
      if (shuffled) b.shuffled_pct = shuffled->groups.at(gid).acc_pct();
      report.best_absent.push_back(std::move(b));
    }
  }
  return report;
}

CdqaReport evaluate_cdqa_files(const std::filesystem::path& references,
                               const std::filesystem::path& predictions, CdqaOptions options) {
  auto refs = read_cdqa_references(references);
  auto preds = read_cdqa_predictions(predictions);
  std::vector<InputProblem> problems = std::move(refs.problems);
  problems.insert(problems.end(), preds.problems.begin(), preds.problems.end());
  if (!problems.empty()) throw InputError(std::move(problems));
  options.references_label = references.string();
  options.predictions_label = predictions.string();
  CdqaReport report = score_cdqa(refs.rows, preds.rows, options);
  report.ignored_answer_fields = preds.ignored_answer_fields;
  return report;
}

json to_json(const CdqaReport& report) {
  json j;
  j["evaluator"] = "covlm-cdqa-eval-v1";
  j["split"] = report.split;
  j["rounding"] = "acc_pct, pct and delta_pp rounded to 3 decimals; counts exact";
  j["eligible"] = report.eligible;
  j["conditions"] = json::object();
  for (const auto& cs : report.conditions) {
    json c;
    for (const auto& [t, s] : cs.objective) c["objective"][t] = score_json(s);
    for (const auto& [t, s] : cs.diagnostics) c["diagnostics"][t] = score_json(s);
    for (const auto& [g, s] : cs.groups) c["groups"][g] = score_json(s);
    c["predictions"] = cs.predictions;
    c["extra_predictions"] = cs.extra_predictions;
    c["ignored_ineligible"] = cs.ignored_ineligible;
    j["conditions"][cs.condition] = std::move(c);
  }
  j["conditions_without_predictions"] = report.conditions_without_predictions;
  j["best_absent"] = json::object();
  for (const auto& b : report.best_absent) {
    j["best_absent"][b.group] = {
        {"condition", b.condition},
        {"tie", b.tie},
        {"compared", b.compared},
        {"valid_pct", round_fixed(b.valid_pct, kJsonDecimals)},
        {"best_absent_pct", round_fixed(b.best_absent_pct, kJsonDecimals)},
        {"shuffled_pct", b.shuffled_pct ? json(round_fixed(*b.shuffled_pct, kJsonDecimals)) : json(nullptr)},
        {"delta_pp", round_fixed(b.delta_pp, kJsonDecimals)},
    };
  }
  j["ignored_answer_fields"] = report.ignored_answer_fields;
  return j;
}

std::string format_cdqa_markdown(const CdqaReport& report) {
  std::string md;
  const auto row = [&](const std::vector<std::string>& cells) {
    md += "| " + join(cells, " | ") + " |\n";
  };
  const auto header = [&](const std::vector<std::string>& cells) {
    row(cells);
    std::vector<std::string> rule{"---"};
    rule.resize(cells.size(), "---:");
    row(rule);
  };

  md += "CDQA accuracy (%) on split " + (report.split.empty() ? std::string("all") : report.split) +
        "; eligible items per condition:";
  for (auto t : kCdqaObjectiveTasks) md += " " + std::string(t) + " " + std::to_string(report.eligible.at(std::string(t)));
  md += ".\n\n";

  std::vector<std::string> h{"Condition"};
  for (auto t : kCdqaObjectiveTasks) h.push_back(task_title(t));
  h.push_back("Overall");
  header(h);
  for (const auto& cs : report.conditions) {
    std::vector<std::string> cells{cs.condition};
    for (auto t : kCdqaObjectiveTasks) cells.push_back(pct_cell(cs.objective.at(std::string(t)).acc_pct()));
    cells.push_back(pct_cell(cs.groups.at("overall").acc_pct()));
    row(cells);
  }

  md += "\nTask groups (%), micro-averaged:\n\n";
  h = {"Condition"};
  for (const auto& g : cdqa_task_groups())
    if (g.id != "overall") h.push_back(task_title(g.id));
  header(h);
  for (const auto& cs : report.conditions) {
    std::vector<std::string> cells{cs.condition};
    for (const auto& g : cdqa_task_groups())
      if (g.id != "overall") cells.push_back(pct_cell(cs.groups.at(std::string(g.id)).acc_pct()));
    row(cells);
  }

  if (!report.best_absent.empty()) {
    md += "\nBest absent (the better of ego_only and blank) and Delta = Valid - Best absent:\n\n";
    header({"Group", "Valid (%)", "Best absent (%)", "Shuffled (%)", "Delta (pp)"});
    for (const auto& b : report.best_absent) {
      std::string who = b.tie ? "ego_only = blank" : b.condition;
      row({task_title(b.group), pct_cell(b.valid_pct), pct_cell(b.best_absent_pct) + " (" + who + ")",
           pct_cell(b.shuffled_pct), signed_cell(b.delta_pp)});
    }
  }

  md += "\nDiagnostics (%), not in Overall:\n\n";
  h = {"Condition"};
  for (auto t : kCdqaDiagnosticTasks) h.push_back(task_title(t));
  header(h);
  for (const auto& cs : report.conditions) {
    std::vector<std::string> cells{cs.condition};
    for (auto t : kCdqaDiagnosticTasks) cells.push_back(pct_cell(cs.diagnostics.at(std::string(t)).acc_pct()));
    row(cells);
  }

  md += "\nAnswers counted wrong without a match (all seven tasks), and rows not scored:\n\n";
  header({"Condition", "Missing", "Unparseable", "Extra (no reference)", "Ineligible (ignored)"});
  for (const auto& cs : report.conditions) {
    int missing = 0, unparseable = 0;
    for (const auto* m : {&cs.objective, &cs.diagnostics})
      for (const auto& [t, s] : *m) {
        missing += s.missing;
        unparseable += s.unparseable;
      }
    row({cs.condition, std::to_string(missing), std::to_string(unparseable),
         std::to_string(cs.extra_predictions), std::to_string(cs.ignored_ineligible)});
  }
  if (!report.conditions_without_predictions.empty())
    md += "\nNot scored (no prediction rows): " + join(report.conditions_without_predictions, ", ") + ".\n";
  return md;
}

}  // namespace covlm::eval
