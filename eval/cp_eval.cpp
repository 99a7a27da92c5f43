#include "eval/cp_eval.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <map>
#include <unordered_map>
#include <utility>

namespace covlm::eval {
namespace {

using json = nlohmann::json;

constexpr int kMetricDecimals = 4;  // the paper prints accuracies to 4 and metres to 3
constexpr int kPctDecimals = 3;
constexpr size_t kMismatchExamples = 5;
constexpr std::array<std::string_view, 7> kCommandNames = {
    "GO_STRAIGHT", "TURN_LEFT", "TURN_RIGHT", "LATERAL_SHIFT", "STOP", "SLOW_DOWN", "UNKNOWN"};
// The public loader's aliases (its canonical_command in data/dataset.py), after upper-casing and
// reading spaces and hyphens as underscores.
constexpr std::array<std::pair<std::string_view, CommandClass>, 10> kCommandAliases = {{
    {"STRAIGHT", CommandClass::GoStraight},
    {"FORWARD", CommandClass::GoStraight},
    {"KEEP_STRAIGHT", CommandClass::GoStraight},
    {"LEFT", CommandClass::TurnLeft},
    {"RIGHT", CommandClass::TurnRight},
    {"MERGE", CommandClass::LateralShift},
    {"LANE_CHANGE", CommandClass::LateralShift},
    {"CHANGE_LANE", CommandClass::LateralShift},
    {"BRAKE", CommandClass::Stop},
    {"DECELERATE", CommandClass::SlowDown},
}};
constexpr std::array<std::string_view, 6> kHorizons = {"0.5s", "1.0s", "1.5s", "2.0s", "2.5s", "3.0s"};

std::optional<CommandClass> from_id(int64_t id) {
  if (id < 0 || id > 6) return std::nullopt;
  return static_cast<CommandClass>(id);
}

// A key of `o` matched case-insensitively ("Command", "WAYPOINTS"); null when absent.
const json& find_ci(const json& o, std::string_view key) {
  static const json kNull;
  for (const auto& [k, v] : o.items())
    if (normalize_key(k) == key) return v;
  return kNull;
}

std::string id_of(const JsonlRow& row, std::vector<InputProblem>& problems, const std::string& file) {
  const json& v = row.value;
  if (auto it = v.find("sample_id"); it != v.end() && it->is_string() && !it->get_ref<const std::string&>().empty())
    return it->get<std::string>();
  // The public code names files and samples {split}_{token}.
  auto s = v.find("split");
  auto t = v.find("token");
  if (s != v.end() && t != v.end() && s->is_string() && (t->is_string() || t->is_number_integer())) {
    const std::string token = t->is_string() ? t->get<std::string>() : std::to_string(t->get<int64_t>());
    return s->get<std::string>() + "_" + token;
  }
  problems.push_back({file, row.line, "sample_id", "a non-empty string (or split and token)"});
  return {};
}

std::string split_of(const JsonlRow& row, const std::string& sample_id) {
  if (auto it = row.value.find("split"); it != row.value.end() && it->is_string()) return it->get<std::string>();
  const size_t u = sample_id.find('_');
  return u == std::string::npos ? std::string() : sample_id.substr(0, u);
}

json field_or_null(const json& o, const char* key) {
  auto it = o.find(key);
  return it == o.end() ? json(nullptr) : *it;
}

std::string fixed_cell(double v, int decimals) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, round_fixed(v, decimals));
  return buf;
}

}  // namespace

std::string_view command_class_name(CommandClass c) { return kCommandNames[static_cast<size_t>(c)]; }

std::optional<CommandClass> parse_command_class(const json& v) {
  if (v.is_number_integer()) {
    if (v.is_number_unsigned() && v.get<uint64_t>() > 6) return std::nullopt;
    return from_id(v.get<int64_t>());
  }
  if (v.is_number_float()) {
    const double d = v.get<double>();
    if (!std::isfinite(d) || d != std::floor(d)) return std::nullopt;
    return from_id(static_cast<int64_t>(d));
  }
  if (!v.is_string()) return std::nullopt;
  std::string u = normalize_key(v.get_ref<const std::string&>());
  while (!u.empty() && u.back() == '.') u.pop_back();
  if (!u.empty() && u.size() <= 2) {
    int id = -1;
    const auto r = std::from_chars(u.data(), u.data() + u.size(), id);
    if (r.ec == std::errc() && r.ptr == u.data() + u.size()) return from_id(id);
  }
  for (auto& c : u) c = static_cast<char>(c >= 'a' && c <= 'z' ? c - 'a' + 'A' : c);
  for (size_t i = 0; i < kCommandNames.size(); ++i)
    if (u == kCommandNames[i]) return static_cast<CommandClass>(i);
  for (const auto& [alias, c] : kCommandAliases)
    if (u == alias) return c;
  return std::nullopt;
}

std::optional<Waypoints> parse_waypoints(const json& v) {
  if (!v.is_array() || v.size() != 6) return std::nullopt;
  Waypoints w{};
  for (size_t i = 0; i < 6; ++i) {
    const json& p = v[i];
    if (!p.is_array() || p.size() != 2) return std::nullopt;
    for (size_t k = 0; k < 2; ++k) {
      if (!p[k].is_number()) return std::nullopt;
      const double d = p[k].get<double>();
      if (!std::isfinite(d)) return std::nullopt;
      w[i][k] = d;
    }
  }
  return w;
}

ParsedPlan parse_plan_fields(const json& command, const json& waypoints) {
  ParsedPlan p;
  const auto c = parse_command_class(command);
  const auto w = parse_waypoints(waypoints);
  p.command_ok = c && *c != CommandClass::Unknown;
  p.waypoints_ok = w.has_value();
  p.parsed = p.command_ok && p.waypoints_ok;
  if (p.parsed) {  // all or nothing: half an answer is an unparseable answer
    p.command = *c;
    p.waypoints = *w;
  }
  return p;
}

ParsedPlan parse_plan_text(std::string_view text) {
  const auto obj = extract_json_object(text, [](const json& o) {
    return !find_ci(o, "command").is_null() || !find_ci(o, "waypoints").is_null();
  });
  if (!obj) {
    ParsedPlan p;
    p.json_found = false;
    return p;
  }
  return parse_plan_fields(find_ci(*obj, "command"), find_ci(*obj, "waypoints"));
}

CpReferenceFile parse_cp_references(std::string_view jsonl, const std::string& file) {
  CpReferenceFile out;
  for (const auto& row : parse_jsonl(jsonl, file, out.problems)) {
    const size_t before = out.problems.size();
    CpReference r;
    r.line = row.line;
    r.sample_id = id_of(row, out.problems, file);
    r.split = split_of(row, r.sample_id);
    const auto c = parse_command_class(field_or_null(row.value, "command"));
    if (!c || *c == CommandClass::Unknown)
      out.problems.push_back({file, row.line, "command",
                              "one of GO_STRAIGHT, TURN_LEFT, TURN_RIGHT, LATERAL_SHIFT, STOP, SLOW_DOWN "
                              "(or an alias or id 0-5; the index never holds UNKNOWN)"});
    else
      r.command = *c;
    const auto w = parse_waypoints(field_or_null(row.value, "waypoints"));
    if (!w)
      out.problems.push_back({file, row.line, "waypoints", "six [x_lateral, y_forward] pairs of finite numbers"});
    else
      r.waypoints = *w;
    if (out.problems.size() == before) out.rows.push_back(std::move(r));
  }
  return out;
}

std::filesystem::path cp_references_in(const std::filesystem::path& release) {
  const auto refs = release / kCpReferencesPath;
  return std::filesystem::exists(refs) ? refs : release / kCpIndexPath;
}

CpReferenceFile read_cp_references(const std::filesystem::path& path) {
  return parse_cp_references(read_text_file(path), path.string());
}

CpPredictionFile parse_cp_predictions(std::string_view jsonl, const std::string& file) {
  CpPredictionFile out;
  for (const auto& row : parse_jsonl(jsonl, file, out.problems)) {
    const size_t before = out.problems.size();
    const json& v = row.value;
    CpPrediction p;
    p.line = row.line;
    p.sample_id = id_of(row, out.problems, file);
    if (auto it = v.find("condition"); it != v.end() && !it->is_null()) {
      const auto c = it->is_string() ? normalize_condition(it->get_ref<const std::string&>()) : std::nullopt;
      if (c) p.condition = *c;
      else out.problems.push_back({file, row.line, "condition", "one of valid, ego_only, blank, shuffled"});
    }
    if (v.contains("pred_command") || v.contains("pred_waypoints")) {
      p.pred_command = field_or_null(v, "pred_command");
      p.pred_waypoints = field_or_null(v, "pred_waypoints");
      p.gt_command = field_or_null(v, "gt_command");
      p.gt_waypoints = field_or_null(v, "gt_waypoints");
    } else {
      auto t = v.find("text");
      if (t == v.end()) t = v.find("response");
      if (t == v.end()) {
        out.problems.push_back({file, row.line, "",
                                "a structured row (pred_command, pred_waypoints) or a raw row (text or response)"});
      } else if (!t->is_string()) {
        out.problems.push_back({file, row.line, t.key(), "a string (the raw model text)"});
      } else {
        p.raw = true;
        p.text = t->get<std::string>();
      }
    }
    if (out.problems.size() == before) out.rows.push_back(std::move(p));
  }
  return out;
}

CpPredictionFile read_cp_predictions(const std::filesystem::path& path) {
  return parse_cp_predictions(read_text_file(path), path.string());
}

CpReport score_cp(const std::vector<CpReference>& references, const std::vector<CpPrediction>& predictions,
                  const CpOptions& options) {
  std::vector<InputProblem> problems;
  std::vector<const CpReference*> refs;
  std::unordered_map<std::string, const CpReference*> ref_at;
  for (const auto& r : references) {
    if (!options.split.empty() && r.split != options.split) continue;
    if (r.command == CommandClass::Unknown) {
      problems.push_back({options.references_label, r.line, "command", "a supported command, not UNKNOWN"});
      continue;
    }
    auto [it, fresh] = ref_at.emplace(r.sample_id, &r);
    if (!fresh) {
      problems.push_back({options.references_label, r.line, "sample_id",
                          "one index row per sample_id; line " + std::to_string(it->second->line) +
                              " has " + r.sample_id + " too"});
      continue;
    }
    refs.push_back(&r);
  }
  if (refs.empty())
    problems.push_back({options.references_label, 0, "split",
                        "at least one index row in split \"" + options.split + "\""});

  // (condition, sample_id) -> prediction; a second row for a key is an error naming both lines.
  std::map<std::string, std::unordered_map<std::string, const CpPrediction*>> by_condition;
  for (const auto& p : predictions) {
    const auto cond = normalize_condition(p.condition);
    if (!cond) {
      problems.push_back({options.predictions_label, p.line, "condition", "one of valid, ego_only, blank, shuffled"});
      continue;
    }
    auto [it, fresh] = by_condition[*cond].emplace(p.sample_id, &p);
    if (!fresh)
      problems.push_back({options.predictions_label, p.line, "sample_id",
                          "one prediction per (sample_id, condition); line " + std::to_string(it->second->line) +
                              " also predicts (" + p.sample_id + ", " + *cond + ")"});
  }
  if (!problems.empty()) throw InputError(std::move(problems));

  CpReport report;
  report.split = options.split;
  report.n_references = static_cast<int>(refs.size());
  for (auto cond_view : kConditions) {
    const std::string cond(cond_view);
    auto preds = by_condition.find(cond);
    if (preds == by_condition.end()) continue;
    CpConditionScores s;
    s.condition = cond;
    s.n = report.n_references;
    std::array<double, 6> sum{};
    for (const CpReference* r : refs) {
      ParsedPlan plan;
      auto it = preds->second.find(r->sample_id);
      if (it == preds->second.end()) {
        ++s.missing;
      } else {
        const CpPrediction& p = *it->second;
        plan = p.raw ? parse_plan_text(p.text) : parse_plan_fields(p.pred_command, p.pred_waypoints);
        if (!plan.json_found) ++s.no_json;
        // The row's own ground truth must be ours, or it was made against another release.
        bool mismatch = false;
        if (!p.gt_command.is_null()) {
          const auto gc = parse_command_class(p.gt_command);
          mismatch = !gc || *gc != r->command;
        }
        if (!p.gt_waypoints.is_null()) {
          const auto gw = parse_waypoints(p.gt_waypoints);
          if (!gw) mismatch = true;
          else
            for (size_t t = 0; t < 6; ++t)
              for (size_t k = 0; k < 2; ++k)
                mismatch = mismatch || std::fabs((*gw)[t][k] - r->waypoints[t][k]) > options.gt_tolerance_m;
        }
        if (mismatch) {
          ++s.gt_mismatches;
          if (s.gt_mismatch_examples.size() < kMismatchExamples) s.gt_mismatch_examples.push_back(r->sample_id);
        }
      }
      if (plan.parsed) ++s.parsed;
      if (!plan.command_ok) ++s.command_unparsed;
      if (!plan.waypoints_ok) ++s.waypoints_unparsed;
      for (size_t t = 0; t < 6; ++t)
        sum[t] += std::hypot(plan.waypoints[t][0] - r->waypoints[t][0], plan.waypoints[t][1] - r->waypoints[t][1]);
      const auto gt = static_cast<size_t>(r->command);
      const auto pc = static_cast<size_t>(plan.command);
      ++s.confusion[gt][pc];
      ++s.per_class[gt].n;
      if (pc == gt) {
        ++s.per_class[gt].correct;
        ++s.command_correct;
      }
      if (plan.command == CommandClass::Unknown) ++s.predicted_unknown;
      else ++s.per_class[pc].predicted;
    }
    for (const auto& [id, p] : preds->second)
      if (!ref_at.count(id)) ++s.extra_predictions;
    for (size_t t = 0; t < 6; ++t) s.l2_m[t] = sum[t] / s.n;
    s.command_accuracy = static_cast<double>(s.command_correct) / s.n;
    // Classes absent from the references are left out; a class absent from the predictions
    // stays in with recall 0.
    double recall_sum = 0;
    int present = 0;
    for (const auto& c : s.per_class) {
      if (c.n == 0) continue;
      recall_sum += static_cast<double>(c.correct) / c.n;
      ++present;
    }
    s.balanced_accuracy = recall_sum / present;
    s.macro_all_classes = recall_sum / kPublicCommandLabels;
    report.conditions.push_back(std::move(s));
  }
  return report;
}

CpReport evaluate_cp_files(const std::filesystem::path& index, const std::filesystem::path& predictions,
                           CpOptions options) {
  auto refs = read_cp_references(index);
  auto preds = read_cp_predictions(predictions);
  std::vector<InputProblem> problems = std::move(refs.problems);
  problems.insert(problems.end(), preds.problems.begin(), preds.problems.end());
  if (!problems.empty()) throw InputError(std::move(problems));
  options.references_label = index.string();
  options.predictions_label = predictions.string();
  return score_cp(refs.rows, preds.rows, options);
}

json to_json(const CpReport& report) {
  const auto m = [](double v) { return round_fixed(v, kMetricDecimals); };
  json j;
  j["evaluator"] = "covlm-cp-eval-v1";
  j["split"] = report.split;
  j["n_references"] = report.n_references;
  j["rounding"] = "metres and fractions rounded to 4 decimals, parse_pct to 3; counts exact";
  j["conditions"] = json::object();
  const CpConditionScores* valid = nullptr;
  for (const auto& s : report.conditions)
    if (s.condition == "valid") valid = &s;
  std::vector<std::string> present;
  if (!report.conditions.empty())
    for (int c = 0; c < kSupportedCommands; ++c)
      if (report.conditions.front().per_class[c].n > 0)
        present.emplace_back(command_class_name(static_cast<CommandClass>(c)));
  j["classes_present"] = present;
  for (const auto& s : report.conditions) {
    json c;
    c["n"] = s.n;
    c["parsed"] = s.parsed;
    c["parse_pct"] = round_fixed(s.parse_pct(), kPctDecimals);
    c["missing"] = s.missing;
    c["no_json"] = s.no_json;
    c["command_unparsed"] = s.command_unparsed;
    c["waypoints_unparsed"] = s.waypoints_unparsed;
    json steps = json::array();
    for (size_t t = 0; t < 6; ++t) {
      c["l2_m"][std::string(kHorizons[t])] = m(s.l2_m[t]);
      steps.push_back(m(s.l2_m[t]));
    }
    c["fde_m"] = m(s.l2_m[5]);
    c["command_correct"] = s.command_correct;
    c["command_accuracy"] = m(s.command_accuracy);
    c["balanced_accuracy"] = m(s.balanced_accuracy);
    for (int k = 0; k < kSupportedCommands; ++k) {
      const auto& pc = s.per_class[k];
      const std::string name(command_class_name(static_cast<CommandClass>(k)));
      c["per_class"][name] = {{"n", pc.n}, {"correct", pc.correct}, {"predicted", pc.predicted},
                              {"recall", pc.n ? json(m(static_cast<double>(pc.correct) / pc.n)) : json(nullptr)}};
      for (int q = 0; q < 7; ++q)
        c["confusion"][name][std::string(command_class_name(static_cast<CommandClass>(q)))] = s.confusion[k][q];
    }
    c["predicted_unknown"] = s.predicted_unknown;
    c["extra_predictions"] = s.extra_predictions;
    c["gt_mismatches"] = s.gt_mismatches;
    c["gt_mismatch_examples"] = s.gt_mismatch_examples;
    // The public code's metric keys, same values.
    c["waypoint_ADE_each_step"] = steps;
    c["final_displacement_error"] = m(s.l2_m[5]);
    c["macro_command_accuracy_present_classes"] = m(s.balanced_accuracy);
    c["macro_command_accuracy_all_classes"] = m(s.macro_all_classes);
    if (valid && &s != valid) c["delta_fde_vs_valid_m"] = m(s.l2_m[5] - valid->l2_m[5]);
    j["conditions"][s.condition] = std::move(c);
  }
  return j;
}

std::string format_cp_markdown(const CpReport& report) {
  std::string md = "CP on split " + report.split + ", " + std::to_string(report.n_references) +
                   " examples; L2 in metres (per step), FDE = L2 at 3.0 s; unparseable answers "
                   "score as UNKNOWN and six zero waypoints.\n\n";
  md += "| Condition | 0.5 s | 1.0 s | 1.5 s | 2.0 s | 2.5 s | FDE | ΔFDE | Acc. | Bal. | Parse (%) |\n";
  md += "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  const CpConditionScores* valid = nullptr;
  for (const auto& s : report.conditions)
    if (s.condition == "valid") valid = &s;
  for (const auto& s : report.conditions) {
    md += "| " + s.condition;
    for (double v : s.l2_m) md += " | " + fixed_cell(v, 3);
    if (!valid) md += " | -";
    else if (&s == valid) md += " | Ref.";
    else {
      char buf[32];
      std::snprintf(buf, sizeof buf, "%+.3f", round_fixed(s.l2_m[5] - valid->l2_m[5], 3));
      md += std::string(" | ") + buf;
    }
    md += " | " + fixed_cell(s.command_accuracy, 4) + " | " + fixed_cell(s.balanced_accuracy, 4) + " | " +
          fixed_cell(s.parse_pct(), 1) + " |\n";
  }

  md += "\nPer-class command recall (correct / references; classes absent from the references are "
        "not in Bal.):\n\n| Class | References |";
  for (const auto& s : report.conditions) md += " " + s.condition + " |";
  md += "\n|---|---:|";
  for (size_t i = 0; i < report.conditions.size(); ++i) md += "---:|";
  md += "\n";
  for (int k = 0; k < kSupportedCommands && !report.conditions.empty(); ++k) {
    const int n = report.conditions.front().per_class[k].n;
    md += "| " + std::string(command_class_name(static_cast<CommandClass>(k))) + " | " + std::to_string(n) + " |";
    for (const auto& s : report.conditions) {
      const auto& pc = s.per_class[k];
      md += n ? " " + fixed_cell(static_cast<double>(pc.correct) / n, 4) + " (" + std::to_string(pc.correct) + ") |"
              : " - |";
    }
    md += "\n";
  }

  md += "\n| Condition | Parsed | Missing | No JSON | Command unparsed | Waypoints unparsed | Extra | GT mismatches |\n";
  md += "|---|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const auto& s : report.conditions) {
    md += "| " + s.condition + " | " + std::to_string(s.parsed) + " | " + std::to_string(s.missing) + " | " +
          std::to_string(s.no_json) + " | " + std::to_string(s.command_unparsed) + " | " +
          std::to_string(s.waypoints_unparsed) + " | " + std::to_string(s.extra_predictions) + " | " +
          std::to_string(s.gt_mismatches) + " |\n";
  }
  return md;
}

}  // namespace covlm::eval
