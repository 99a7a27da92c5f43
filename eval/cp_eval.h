// CP scoring (paper §5 "CP results", Table "Roadside-input controls", Appendix C "Trajectory
// metrics", "Command metrics", "Zero-shot output scoring"): L2 at 0.5 ... 2.5 s and FDE (L2 at
// 3.0 s), each the per-step error averaged over examples (not a running average); command
// accuracy; balanced accuracy over the command classes present in the references; Parse %.
//
// Parse rules (paper, applied to every prediction, structured or raw):
// - A prediction is parsed when it yields a supported command (one of the six; UNKNOWN is not
//   supported) AND exactly six finite two-dimensional waypoints. The paper defines one Parse %
//   over both together, so there is no separate command or waypoint parse rate in the metric;
//   the report still counts which part failed (command_unparsed, waypoints_unparsed, no_json)
//   so a user can see why.
// - An unparseable prediction scores as the UNKNOWN command and six zero waypoints, and stays in
//   every denominator. A missing prediction is unparseable. Parsed coordinates are scored as
//   given: no clipping.
// - The paper reports no mean over the six steps, so there is no ADE average here; the public
//   key `waypoint_ADE_each_step` is the six per-step values.
//
// Rows without `condition` are the valid condition. Each condition present in the predictions
// is scored against all reference rows of the split.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/answer_normalize.h"

namespace covlm::eval {

// Where the release keeps the CP index, relative to the release directory.
inline constexpr std::string_view kCpIndexPath = "index.jsonl";
// The CP references: every CP example of both splits, whatever the review (the index holds only
// the examples whose rationale passed, so it cannot be the evaluation set of a release in review).
inline constexpr std::string_view kCpReferencesPath = "cp_eval/references.jsonl";
// kCpReferencesPath in `release`, or kCpIndexPath for a release written before it existed.
std::filesystem::path cp_references_in(const std::filesystem::path& release);

// Ids as the public code and covlm::Command use them (builder/layers/planning.h).
enum class CommandClass : int {
  GoStraight = 0, TurnLeft = 1, TurnRight = 2, LateralShift = 3, Stop = 4, SlowDown = 5,
  Unknown = 6
};
inline constexpr int kSupportedCommands = 6;  // UNKNOWN is not a class a reference can have
// The public metrics' `macro_command_accuracy_all_classes` averages the recall over all seven
// labels of its COMMANDS list, UNKNOWN included (which no reference has, so it adds 0) and a
// class absent from the references as 0.
inline constexpr int kPublicCommandLabels = 7;
std::string_view command_class_name(CommandClass c);  // "GO_STRAIGHT", ...
// Names, the public loader's aliases (STRAIGHT/FORWARD/KEEP_STRAIGHT, LEFT, RIGHT,
// MERGE/LANE_CHANGE/CHANGE_LANE, BRAKE, DECELERATE), integer ids 0..6 (also as an integral float or a digit string). Case-insensitive;
// spaces and hyphens read as underscores ("Go straight", "lane-change"). "UNKNOWN" / 6 parse to
// Unknown; anything else is nullopt.
std::optional<CommandClass> parse_command_class(const nlohmann::json& v);

// Six [x_lateral (right +), y_forward] pairs in metres at 0.5 ... 3.0 s.
using Waypoints = std::array<std::array<double, 2>, 6>;
// Exactly six lists of exactly two finite numbers; anything else is nullopt.
std::optional<Waypoints> parse_waypoints(const nlohmann::json& v);

// What the evaluator extracts from one prediction.
struct ParsedPlan {
  bool parsed = false;        // command_ok && waypoints_ok
  bool json_found = true;     // raw text held a JSON object with "command" or "waypoints"
  bool command_ok = false;
  bool waypoints_ok = false;
  CommandClass command = CommandClass::Unknown;  // Unknown unless parsed
  Waypoints waypoints{};                         // zeros unless parsed
};
// Structured fields (pred_command, pred_waypoints); a null json means the field is absent.
ParsedPlan parse_plan_fields(const nlohmann::json& command, const nlohmann::json& waypoints);
// Raw model text holding {"command": ..., "waypoints": ...}, possibly fenced or with prose
// around it; keys matched case-insensitively.
ParsedPlan parse_plan_text(std::string_view text);

// One row of the release's index.jsonl (only the fields scoring needs).
struct CpReference {
  std::string sample_id;
  std::string split;
  CommandClass command = CommandClass::Unknown;
  Waypoints waypoints{};
  int line = 0;
};

struct CpPrediction {
  std::string sample_id;
  std::string condition = "valid";
  bool raw = false;                 // true: `text` holds raw model output
  std::string text;
  nlohmann::json pred_command;      // structured rows; null when absent
  nlohmann::json pred_waypoints;
  nlohmann::json gt_command;        // optional, cross-checked against the index
  nlohmann::json gt_waypoints;
  int line = 0;
};

struct CpReferenceFile {
  std::vector<CpReference> rows;
  std::vector<InputProblem> problems;
};
struct CpPredictionFile {
  std::vector<CpPrediction> rows;
  std::vector<InputProblem> problems;
};

// Index rows: sample_id (or split + token), split (default: the sample id's prefix), command
// (a supported class), waypoints (six finite pairs). Other fields are not read.
CpReferenceFile parse_cp_references(std::string_view jsonl, const std::string& file);
CpReferenceFile read_cp_references(const std::filesystem::path& path);
// Structured rows (pred_command and/or pred_waypoints present) or raw rows (text or response).
// A bad prediction value is a parse failure, not an input problem; a row that is neither kind,
// lacks an id, or names an unknown condition is an input problem.
CpPredictionFile parse_cp_predictions(std::string_view jsonl, const std::string& file);
CpPredictionFile read_cp_predictions(const std::filesystem::path& path);

struct CpOptions {
  std::string split = "val";
  double gt_tolerance_m = 1e-3;  // a row's gt_waypoints further than this from the index disagree
  std::string references_label = "references";
  std::string predictions_label = "predictions";
};

struct ClassRecall {
  int n = 0;          // references of this class
  int correct = 0;
  int predicted = 0;  // predictions of this class (any reference)
};

struct CpConditionScores {
  std::string condition;
  int n = 0;       // references of the split: every metric's denominator
  int parsed = 0;
  int missing = 0;
  int no_json = 0;             // raw text without a JSON object holding command/waypoints
  int command_unparsed = 0;    // includes missing and no_json
  int waypoints_unparsed = 0;  // includes missing and no_json
  std::array<double, 6> l2_m{};  // per step, mean over n
  int command_correct = 0;
  double command_accuracy = 0;   // fraction
  double balanced_accuracy = 0;  // mean recall over classes with n > 0
  double macro_all_classes = 0;  // sum of recalls / kPublicCommandLabels
  std::array<ClassRecall, kSupportedCommands> per_class{};
  // confusion[reference class][predicted class], predicted including UNKNOWN (6).
  std::array<std::array<int, 7>, kSupportedCommands> confusion{};
  int predicted_unknown = 0;
  int extra_predictions = 0;   // sample ids not in the split's references
  int gt_mismatches = 0;       // rows whose gt_command / gt_waypoints disagree with the index
  std::vector<std::string> gt_mismatch_examples;  // the first few sample ids
  double parse_pct() const { return n ? 100.0 * parsed / n : 0.0; }
};

struct CpReport {
  std::string split;
  int n_references = 0;
  std::vector<CpConditionScores> conditions;  // present ones, in valid, ego_only, blank, shuffled order
};

// Throws InputError naming every problem: duplicate reference sample ids, duplicate predictions
// (sample_id, condition) with both lines, unknown conditions, no reference in the split.
CpReport score_cp(const std::vector<CpReference>& references,
                  const std::vector<CpPrediction>& predictions, const CpOptions& options = {});
CpReport evaluate_cp_files(const std::filesystem::path& index, const std::filesystem::path& predictions,
                           CpOptions options = {});

// Sorted keys, metres and fractions rounded to 4 decimals, Parse % to 3; per condition our keys
// and the public metrics keys (waypoint_ADE_each_step, final_displacement_error,
// command_accuracy, macro_command_accuracy_present_classes, macro_command_accuracy_all_classes);
// delta_fde_vs_valid_m from
// unrounded values.
nlohmann::json to_json(const CpReport& report);
// The paper's table (L2 per horizon, FDE, ΔFDE, Acc., Bal., Parse %) and the per-class recall.
std::string format_cp_markdown(const CpReport& report);

}  // namespace covlm::eval
