// CDQA scoring (paper §5 "CDQA results", Appendix C "CDQA accuracy", Appendix D task groups):
// exact-answer accuracy per condition and task over the eligible items, Overall as the
// micro-average over the five objective tasks, Best absent (the better of ego-only and blank,
// named) and Delta = Valid - Best absent, the task-group table, and the two source-role
// diagnostics reported apart from Overall.
//
// Reading is a thin layer over plain rows: parse_* take JSONL text (tests and benchmarks build
// rows in memory), read_* take a path, evaluate_cdqa_files does both and scores.
//
// Rules this scorer applies (docs for the lead's `covlm eval cdqa`):
// - Every eligible reference is in its task's denominator under every scored condition. A
//   missing prediction counts as wrong (and as missing); an answer that does not normalise
//   counts as wrong (and as unparseable). Ineligible references are not scored; predictions
//   for them are ignored and counted.
// - A condition is scored when the prediction file has at least one row for it; conditions
//   without any row are listed, not scored as 0 %, so a valid-only file does not report a
//   0 % Best absent. Best absent compares the scored ones of ego_only and blank.
// - Best absent is chosen on exact fractions (cross-multiplied counts), not on rounded
//   percentages; a tie names ego_only and sets `tie`.
// - A raw response whose text holds no JSON object with a task key makes all seven tasks of
//   that (sample, condition) unparseable. A bundle (or raw JSON) without a task's key leaves that
//   task missing. Keys are matched after lower-casing and mapping ' ' and '-' to '_'; unknown
//   keys are ignored and counted. An answer given as {"answer": X} is read as X.
// - JSON null is not an answer (unparseable), not N/A and not the empty list.
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/answer_normalize.h"

namespace covlm::eval {

// Where the release keeps the references, relative to the release directory.
inline constexpr std::string_view kCdqaReferencesPath = "cdqa_eval/references.jsonl";

inline constexpr std::array<std::string_view, 5> kCdqaObjectiveTasks = {
    "ego_view_prediction", "roadside_view_prediction", "maneuver_qa", "roadside_only_objects",
    "nearest_roadside_distance"};
inline constexpr std::array<std::string_view, 2> kCdqaDiagnosticTasks = {"roadside_constraint",
                                                                        "evidence_tier"};

enum class AnswerForm { Option, TokenList, Distance };
// nullopt for a task id that is none of the seven.
std::optional<AnswerForm> cdqa_answer_form(std::string_view task);
bool is_objective_task(std::string_view task);

// Task groups (Appendix D): "overall" (the five), "prediction", "maneuver_qa", "v2x_evidence",
// "objective_excluding_maneuver_qa", in report order.
struct TaskGroup {
  std::string_view id;
  std::vector<std::string_view> tasks;
};
const std::vector<TaskGroup>& cdqa_task_groups();

// One row of cdqa_eval/references.jsonl.
struct CdqaReference {
  std::string sample_id;
  std::string split;
  std::string task;
  std::string kind;         // "objective" / "diagnostic"
  std::string template_id;
  nlohmann::json answer;
  std::vector<std::string> options;  // empty for free-form tasks
  bool eligible = true;
  std::string exclusion_reason;
  int line = 0;  // 0 when built in memory
};

// One (sample, condition, task) answer. Bundle and raw rows are expanded into these.
struct CdqaPrediction {
  std::string sample_id;
  std::string condition;  // one of kConditions
  std::string task;       // one of the seven
  nlohmann::json answer;  // as the model gave it
  bool response_unparseable = false;  // raw text held no usable JSON object
  int line = 0;
};

struct CdqaReferenceFile {
  std::vector<CdqaReference> rows;
  std::vector<InputProblem> problems;
};
struct CdqaPredictionFile {
  std::vector<CdqaPrediction> rows;
  std::vector<InputProblem> problems;
  int ignored_answer_fields = 0;  // bundle keys that are no task id
};

// Per-row checks (field types, task ids, an eligible reference's answer normalises against its
// options); duplicates are checked by score_cdqa, which sees rows from any source.
CdqaReferenceFile parse_cdqa_references(std::string_view jsonl, const std::string& file);
CdqaReferenceFile read_cdqa_references(const std::filesystem::path& path);
// Rows: {sample_id, condition, task, answer}, {sample_id, condition, answers: {task: answer}},
// or {sample_id, condition, response|text: "<raw model text>"}.
CdqaPredictionFile parse_cdqa_predictions(std::string_view jsonl, const std::string& file);
CdqaPredictionFile read_cdqa_predictions(const std::filesystem::path& path);

// The canonical key an answer normalises to for this reference's task and options (what
// "correct" compares); nullopt when it does not normalise.
std::optional<std::string> normalize_cdqa_answer(const CdqaReference& ref, const nlohmann::json& answer);

struct CdqaOptions {
  std::string split = "val";  // references of other splits are left out; "" keeps all
  // Names used in problems (the *_files wrapper passes the paths).
  std::string references_label = "references";
  std::string predictions_label = "predictions";
};

struct TaskScore {
  int correct = 0;
  int n = 0;            // eligible references
  int missing = 0;      // no prediction (counted wrong)
  int unparseable = 0;  // an answer that does not normalise (counted wrong)
  std::optional<double> acc_pct() const;  // nullopt when n == 0
};

struct CdqaConditionScores {
  std::string condition;
  std::map<std::string, TaskScore> objective;    // the five tasks
  std::map<std::string, TaskScore> diagnostics;  // the two, never in a group
  std::map<std::string, TaskScore> groups;       // cdqa_task_groups(), micro-averaged
  int predictions = 0;          // rows with this condition
  int extra_predictions = 0;    // for a (sample, task) with no reference in the split
  int ignored_ineligible = 0;   // for an ineligible reference
};

struct BestAbsent {
  std::string group;      // a cdqa_task_groups() id
  std::string condition;  // "ego_only" or "blank"
  bool tie = false;       // ego_only and blank equal; condition is then "ego_only"
  std::vector<std::string> compared;  // the scored ones of ego_only, blank
  double valid_pct = 0;
  double best_absent_pct = 0;
  std::optional<double> shuffled_pct;  // when shuffled is scored
  double delta_pp = 0;      // valid - best absent, from unrounded values
};

struct CdqaReport {
  std::string split;
  std::map<std::string, int> eligible;  // per task, the same under every condition
  std::vector<CdqaConditionScores> conditions;  // scored ones, in kConditions order
  std::vector<std::string> conditions_without_predictions;
  std::vector<BestAbsent> best_absent;  // per group, when valid and ego_only or blank are scored
  int ignored_answer_fields = 0;  // from the reader (CdqaPredictionFile); evaluate_cdqa_files sets it
};

// Throws InputError naming every problem: duplicate references (sample_id, task), duplicate
// predictions (sample_id, condition, task) with both lines, unknown task or condition ids in
// in-memory rows, an eligible reference whose answer does not normalise, no eligible reference.
CdqaReport score_cdqa(const std::vector<CdqaReference>& references,
                      const std::vector<CdqaPrediction>& predictions, const CdqaOptions& options = {});

// Reads both files and scores; throws InputError with every reading problem, else as score_cdqa.
CdqaReport evaluate_cdqa_files(const std::filesystem::path& references,
                               const std::filesystem::path& predictions, CdqaOptions options = {});

// Sorted keys; percentages and pp rounded to 3 decimals; counts exact.
nlohmann::json to_json(const CdqaReport& report);
// Tables as the paper prints them (one decimal): per task, task groups, Best absent / Delta,
// diagnostics, and the missing / unparseable counts.
std::string format_cdqa_markdown(const CdqaReport& report);

}  // namespace covlm::eval
