#include "eval/run/eval_report.h"

#include <cstdio>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>

#include "covlm/version.h"
#include "eval/answer_normalize.h"
#include "eval/cdqa_eval.h"
#include "eval/run/charts.h"
#include "eval/run/run_files.h"

namespace covlm::evalrun {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr std::array<const char*, 6> kHorizonKeys = {"0.5s", "1.0s", "1.5s", "2.0s", "2.5s", "3.0s"};

const char* condition_title(std::string_view c) {
  if (c == "valid") return "Valid";
  if (c == "ego_only") return "Ego-only";
  if (c == "blank") return "Blank";
  return "Shuffled";
}

std::optional<double> num(const json& j) {
  if (j.is_number()) return j.get<double>();
  return std::nullopt;
}

// j[a][b]...: null when a step is missing.
const json& at(const json& j, std::initializer_list<std::string_view> path) {
  static const json kNull;
  const json* p = &j;
  for (auto k : path) {
    if (!p->is_object()) return kNull;
    const auto it = p->find(std::string(k));
    if (it == p->end()) return kNull;
    p = &*it;
  }
  return *p;
}

std::string cell(const std::optional<double>& v, const char* f = "%.1f") {
  if (!v) return "-";
  char b[32];
  std::snprintf(b, sizeof b, f, *v);
  return b;
}

std::string signed_cell(const std::optional<double>& v, const char* f) {
  if (!v) return "-";
  return (*v >= 0 ? "+" : "") + cell(v, f);
}

std::string row(const std::vector<std::string>& cells) {
  std::string s = "|";
  for (const auto& c : cells) s += " " + c + " |";
  return s + "\n";
}

// The first `text` columns left-aligned, the numbers right-aligned.
std::string rule(size_t n, size_t text = 1) {
  std::string s = "|";
  for (size_t i = 0; i < n; ++i) s += i < text ? "---|" : "---:|";
  return s + "\n";
}

// "incomplete: 5.0% answered" for a run with a request left without an answer, else "".
std::string incomplete_mark(const RunSummary& r) {
  if (r.answered >= r.asked) return "";
  char b[64];
  std::snprintf(b, sizeof b, "incomplete: %.1f%% answered",
                r.asked > 0 ? 100.0 * static_cast<double>(r.answered) / static_cast<double>(r.asked) : 0.0);
  return b;
}

// Tables and figures name runs by the served model; two runs of one model get their folder
// names too; an incomplete run carries its answered share everywhere it is named.
std::vector<std::string> labels(const std::vector<RunSummary>& runs) {
  std::map<std::string, int> seen;
  for (const auto& r : runs) ++seen[r.task + "\n" + r.label];
  std::vector<std::string> out;
  for (const auto& r : runs) {
    std::string name = seen[r.task + "\n" + r.label] > 1 ? r.label + " (" + r.dir.filename().string() + ")" : r.label;
    if (const std::string mark = incomplete_mark(r); !mark.empty()) name += " [" + mark + "]";
    out.push_back(std::move(name));
  }
  return out;
}

struct Built {
  std::string md;
  json j = json::object();
  std::vector<ChartSeries> by_condition;  // CDQA Overall per condition, one series per run
};

Built cdqa_section(const std::vector<const RunSummary*>& runs, const std::vector<std::string>& names) {
  Built b;
  b.md += "## CDQA\n\nExact-answer accuracy (%) over the eligible items of each task, the same items under every "
          "condition; Overall is the micro-average over the five objective tasks; Best absent is the better of "
          "ego-only and blank (named); Delta = Valid - Best absent (pp, from unrounded values).\n\n";
  b.md += row({"Model", "Valid (%)", "Best absent (%)", "Shuffled (%)", "Delta (pp)"}) + rule(5);
  for (size_t i = 0; i < runs.size(); ++i) {
    const json& ba = at(runs[i]->scores, {"best_absent", "overall"});
    const json& s = runs[i]->scores;
    std::string best = "-";
    if (!ba.is_null()) best = cell(num(ba["best_absent_pct"])) + " (" + condition_title(ba.value("condition", "")) +
                              (ba.value("tie", false) ? ", tie" : "") + ")";
    const auto valid = num(at(s, {"conditions", "valid", "groups", "overall", "acc_pct"}));
    const auto shuffled = num(at(s, {"conditions", "shuffled", "groups", "overall", "acc_pct"}));
    b.md += row({names[i], cell(valid), best, cell(shuffled), ba.is_null() ? "-" : signed_cell(num(ba["delta_pp"]), "%.1f")});
    b.j["overall"][names[i]] = {{"valid_pct", valid ? json(*valid) : json()},
                                {"best_absent", ba},
                                {"shuffled_pct", shuffled ? json(*shuffled) : json()}};
  }
  auto by_condition = [&](const std::string& title, std::initializer_list<std::string_view> kind, const std::string& id,
                          const char* json_key, bool chart) {
    b.md += "\n### " + title + "\n\n" + row({"Model", "Valid", "Ego-only", "Blank", "Shuffled"}) + rule(5);
    for (size_t i = 0; i < runs.size(); ++i) {
      std::vector<std::string> cells{names[i]};
      ChartSeries series{names[i], {}};
      for (std::string_view c : eval::kConditions) {
        const json& cs = at(runs[i]->scores, {"conditions", c});
        const json* node = &cs;
        for (auto k : kind) node = &at(*node, {k});
        const auto v = num(at(*node, {id, "acc_pct"}));
        cells.push_back(cell(v));
        series.values.push_back(v);
        b.j[json_key][id][names[i]][std::string(c)] = v ? json(*v) : json();
      }
      b.md += row(cells);
      if (chart) b.by_condition.push_back(std::move(series));
    }
  };
  by_condition("Overall by condition (%)", {"groups"}, "overall", "groups", true);
  const json& eligible = runs.front()->scores.value("eligible", json::object());
  for (auto t : eval::kCdqaObjectiveTasks)
    by_condition(std::string(t) + " (%), " + std::to_string(eligible.value(std::string(t), 0)) + " eligible",
                 {"objective"}, std::string(t), "tasks", false);
  for (const auto& g : eval::cdqa_task_groups())
    if (g.id != "overall") by_condition("Group " + std::string(g.id) + " (%)", {"groups"}, std::string(g.id), "groups", false);
  for (auto t : eval::kCdqaDiagnosticTasks)
    by_condition("Diagnostic " + std::string(t) + " (%), not in Overall", {"diagnostics"}, std::string(t), "diagnostics",
                 false);
  return b;
}

struct CpBuilt {
  std::string md;
  json j = json::object();
  std::vector<ChartSeries> l2;   // valid, per run
  std::vector<ChartSeries> fde;  // per run, per condition
};

CpBuilt cp_section(const std::vector<const RunSummary*>& runs, const std::vector<std::string>& names) {
  CpBuilt b;
  b.md += "## CP\n\nL2 (m) per horizon, FDE = L2 at 3.0 s, Delta FDE = control - valid (before rounding); Acc. and "
          "Bal. are command accuracy and balanced accuracy; unparseable answers score as UNKNOWN and six zero "
          "waypoints and stay in every denominator.\n\n";
  b.md += row({"Model", "Roadside input", "0.5 s", "1.0 s", "1.5 s", "2.0 s", "2.5 s", "FDE", "Delta FDE", "Acc.", "Bal.",
               "Parse %", "n"}) +
          rule(13, 2);
  for (size_t i = 0; i < runs.size(); ++i) {
    ChartSeries fde{names[i], {}};
    for (std::string_view c : eval::kConditions) {
      const json& s = at(runs[i]->scores, {"conditions", c});
      fde.values.push_back(num(at(s, {"fde_m"})));
      if (s.is_null()) continue;
      std::vector<std::string> cells{names[i], condition_title(c)};
      ChartSeries l2{names[i], {}};
      for (const char* h : kHorizonKeys) {
        const auto v = num(at(s, {"l2_m", h}));
        l2.values.push_back(v);
        if (std::string_view(h) != "3.0s") cells.push_back(cell(v, "%.3f"));
      }
      cells.push_back(cell(num(s["fde_m"]), "%.3f"));
      cells.push_back(c == "valid" ? "Ref." : signed_cell(num(at(s, {"delta_fde_vs_valid_m"})), "%.3f"));
      cells.push_back(cell(num(s["command_accuracy"]), "%.4f"));
      cells.push_back(cell(num(s["balanced_accuracy"]), "%.4f"));
      cells.push_back(cell(num(s["parse_pct"]), "%.1f"));
      cells.push_back(std::to_string(s.value("n", 0)));
      b.md += row(cells);
      b.j[names[i]][std::string(c)] = {{"l2_m", s["l2_m"]},
                                       {"fde_m", s["fde_m"]},
                                       {"delta_fde_vs_valid_m", at(s, {"delta_fde_vs_valid_m"})},
                                       {"command_accuracy", s["command_accuracy"]},
                                       {"balanced_accuracy", s["balanced_accuracy"]},
                                       {"parse_pct", s["parse_pct"]},
                                       {"n", s["n"]}};
      if (c == "valid") b.l2.push_back(std::move(l2));
    }
    b.fde.push_back(std::move(fde));
  }
  return b;
}

}  // namespace

ReportFiles write_report(const std::vector<fs::path>& dirs, const fs::path& out) {
  if (dirs.empty()) throw std::runtime_error("eval report: no run folder given");
  std::vector<RunSummary> runs;
  for (const auto& d : dirs) runs.push_back(read_run(d));
  const std::vector<std::string> names = labels(runs);
  std::vector<const RunSummary*> cdqa, cp;
  std::vector<std::string> cdqa_names, cp_names;
  for (size_t i = 0; i < runs.size(); ++i) {
    (runs[i].task == "cdqa" ? cdqa : cp).push_back(&runs[i]);
    (runs[i].task == "cdqa" ? cdqa_names : cp_names).push_back(names[i]);
  }
  // Runs side by side are comparable only on the same release.
  std::set<std::string> manifests;
  for (const auto& r : runs) manifests.insert(at(r.run, {"release", "manifest_sha256"}).get<std::string>());

  ReportFiles f;
  f.markdown = "# CoVLM-Bench evaluation report\n\n";
  if (manifests.size() > 1)
    f.markdown += "**Warning: these runs are on " + std::to_string(manifests.size()) +
                  " different releases (manifest hashes differ); their numbers are not comparable.**\n\n";
  f.markdown += row({"Model", "Task", "Asked for", "Release manifest", "Frames", "Answered", "Image budget", "Decoding", "Run"}) +
                rule(9, 9);
  json runs_json = json::array();
  for (size_t i = 0; i < runs.size(); ++i) {
    const json& r = runs[i].run;
    const std::string manifest = at(r, {"release", "manifest_sha256"}).get<std::string>();
    const std::string frames = std::to_string(r.value("frames", 0)) + (r.value("limited", false) ? " (--limit)" : "");
    const bool modified = !at(r, {"release", "modified_files"}).empty();
    const json budget = r.value("image_pixel_budget", json("the prompts'"));
    f.markdown += row({names[i], runs[i].task, runs[i].model, manifest.substr(0, 12) + (modified ? " (files modified)" : ""),
                       frames, std::to_string(runs[i].answered) + " of " + std::to_string(runs[i].asked),
                       budget.is_number() ? std::to_string(budget.get<int64_t>()) : budget.get<std::string>(),
                       r.value("decoding", json()).dump(), runs[i].dir.string()});
    runs_json.push_back({{"name", names[i]},
                         {"dir", runs[i].dir.string()},
                         {"task", runs[i].task},
                         {"model", r["model"]},
                         {"release", r["release"]},
                         {"decoding", r["decoding"]},
                         {"frames", r["frames"]},
                         {"limited", r["limited"]},
                         {"answered", runs[i].answered},
                         {"asked", runs[i].asked},
                         {"complete", runs[i].answered >= runs[i].asked},
                         {"image_pixel_budget", r.value("image_pixel_budget", json())},
                         {"toolkit_version", r["toolkit_version"]}});
  }
  f.markdown += "\n";
  f.json = {{"format", "covlm-eval-report-v1"}, {"toolkit_version", kToolkitVersion}, {"runs", runs_json}};

  fs::create_directories(out / "figures");
  if (!cdqa.empty()) {
    Built b = cdqa_section(cdqa, cdqa_names);
    f.markdown += b.md + "\n";
    f.json["cdqa"] = b.j;
    std::vector<std::string> cats;
    for (auto c : eval::kConditions) cats.emplace_back(condition_title(c));
    const fs::path p = out / "figures" / "cdqa_accuracy_by_condition.png";
    write_png(bar_chart({"CDQA Overall accuracy by roadside-input condition", "roadside input", "Overall accuracy (%)"},
                        cats, b.by_condition, 100.0),
              p);
    f.figures.push_back(p.string());
  }
  if (!cp.empty()) {
    CpBuilt b = cp_section(cp, cp_names);
    f.markdown += b.md + "\n";
    f.json["cp"] = b.j;
    const fs::path p = out / "figures" / "cp_l2_by_horizon.png";
    write_png(line_chart({"CP trajectory L2 by horizon (valid roadside input)", "horizon", "L2 (m)", "%.2f"},
                         {"0.5 s", "1.0 s", "1.5 s", "2.0 s", "2.5 s", "3.0 s"}, b.l2),
              p);
    f.figures.push_back(p.string());
    std::vector<std::string> cats;
    for (auto c : eval::kConditions) cats.emplace_back(condition_title(c));
    const fs::path q = out / "figures" / "cp_fde_by_condition.png";
    write_png(bar_chart({"CP FDE (L2 at 3.0 s) by roadside-input condition", "roadside input", "FDE (m)", "%.2f"}, cats,
                        b.fde),
              q);
    f.figures.push_back(q.string());
  }
  f.json["figures"] = json::array();
  for (const auto& p : f.figures) f.json["figures"].push_back(fs::path(p).lexically_relative(out).string());
  write_file_atomic(out / "report.md", f.markdown);
  write_file_atomic(out / "report.json", f.json.dump(1) + "\n");
  return f;
}

}  // namespace covlm::evalrun
