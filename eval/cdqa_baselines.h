// Text-only baselines for CDQA (rules-v2; the validity report of a release): strategies that read
// only the prompt rows (questions, options, catalog) and never an image, scored with the same
// scorer a model's predictions get (score_cdqa). If any of them does well, the benchmark measures
// reading the prompt, not seeing the views.
//
// Strategies:
// - constant: one fixed answer per task (every option of an option task; [] and "N/A" for the
//   free-form ones), each reported per task;
// - best constant: per task and condition the constant with the most correct answers (chosen on
//   the references themselves: an upper bound for any constant strategy);
// - catalog heuristic: per task several rules over the catalog and the tokens the questions
//   name (the roadside-view question names a roadside-only object; the ego-view one an
//   ego-grounded one; positions and distances are printed, and the ego side labels only what its
//   camera sees, so a position outside a field-of-view cone can only be roadside-only), and per
//   task and condition the best of them, again chosen on the references: an adversary that
//   tries hard.
//
// - question_tokens (rules-v3): the tokens the questions name and the catalog does not list,
//   as the roadside-only list;
// - label_reader (rules-v3): a perfect reader of the labels drawn on the images a condition shows
//   (the drawing's own record, cdqa_eval/views.jsonl, not OCR): roadside-only = tokens on a
//   non-first image absent from the catalog, nearest = the smallest such label distance; the
//   other tasks as best_constant. Not text-only: it shows what the views answer.
//
// Targets (the report checks each, with its figure): no text-only strategy above 15 % on
// roadside-only objects or nearest roadside distance in any condition; label_reader >= 95 % on
// both under valid and <= 15 % under ego_only, blank and shuffled; under ego_only and blank no
// text-only strategy's Overall more than 5 points above the best constant's.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/cdqa_eval.h"

namespace covlm::eval {

struct BaselineTargets {
  double max_roadside_task_pct = 15.0;      // roadside_only_objects, nearest_roadside_distance
  double max_overall_gain_absent_pp = 5.0;  // over the best constant, under ego_only and blank
  double min_label_reader_valid_pct = 95.0; // label_reader on both roadside tasks under valid
};

// One target of the report: its figure and where it comes closest to failing.
struct TargetCheck {
  std::string id, says;
  double limit = 0;
  double figure = 0;
  std::string strategy, condition, task;  // the closest strategy (or rule) and where
  bool met = false;
};

struct BaselineRow {
  std::string strategy;  // "best_constant", "catalog_heuristic", "question_tokens", "label_reader"
  std::string condition;
  std::map<std::string, double> task_pct;    // the seven tasks (when eligible items exist)
  std::map<std::string, std::string> chosen;  // task -> the constant / rule that was best
  double overall_pct = 0;
};

struct BaselineReport {
  std::vector<BaselineRow> rows;  // per strategy (the order above), per condition in table order
  // Every constant and every heuristic rule, per task (the same under every condition: text
  // does not change with the condition), over the first condition's eligible references.
  std::map<std::string, std::map<std::string, double>> per_rule_pct;
  std::map<std::string, int> eligible;
  BaselineTargets targets;
  double max_roadside_task_pct = 0;     // over text-only strategies (incl. every rule) and conditions
  double max_overall_gain_absent_pp = 0;
  double label_reader_valid_min_pct = 0;    // the smaller of its two roadside tasks under valid
  double label_reader_control_max_pct = 0;  // the largest under ego_only, blank, shuffled
  std::vector<TargetCheck> checks;      // text-only roadside, label reader valid, its controls, Overall gain
  bool passed = false;                  // every check met
};

// `prompts_jsonl`, `references_jsonl` and `views_jsonl` are the release's cdqa_eval files
// (views.jsonl empty for a release without annotated views: the label reader then reads
// nothing). Throws InputError for unreadable rows.
BaselineReport text_only_baselines(std::string_view prompts_jsonl, std::string_view references_jsonl,
                                   std::string_view views_jsonl, const BaselineTargets& targets = {});
nlohmann::json to_json(const BaselineReport& r);
std::string format_baselines_markdown(const BaselineReport& r);

}  // namespace covlm::eval
