// Golden tests for what the public CoVLM-Bench code reads and writes (../shared/spec/
// covlm-bench-formats.md), the expected bytes written by hand from its documented behaviour:
// the index builder's row for a known L4 file (format_l4_target with three parts,
// json.dumps(ensure_ascii=False), Python float repr, Path joining), the three-part parser's
// verdicts, its structured prediction rows (condition `normal`, canonical_command's aliases,
// macro_command_accuracy_all_classes), and the category vocabulary of rules-v2.
#include <gtest/gtest.h>

#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/layers/categories.h"
#include "eval/answer_normalize.h"
#include "eval/cdqa_eval.h"
#include "eval/cp_eval.h"
#include "exports/public_index.h"

namespace covlm {
namespace {

using nlohmann::json;
using Errors = std::vector<std::string>;

// An L4 file as the builder finds it: unsorted whitespace in the parts, integer waypoint
// coordinates, a tab, quotes and a non-ASCII character in the text.
constexpr const char* kL4File = R"({
 "critical_object_ids": ["E1", "I2"],
 "ego_image": "data/V2X-Seq-SPD/vehicle-side/image/000123.jpg",
 "gt_action": {"command": "GO_STRAIGHT", "command_id": 0, "horizon_sec": 3.0,
  "natural_language": "The ego vehicle goes straight (GO_STRAIGHT) over the next 3.0 s.",
  "waypoints": [[0, 1.5], [0.012, 3.1], [-0.25, 4.75], [1e-05, 6.0], [0.1, 7.333], [0.3, 9]]},
 "infra_image": "data/V2X-Seq-SPD/infrastructure-side/image/004567.jpg",
 "infra_only_critical_ids": ["I2"],
 "input_bundle": {"l2_path": null, "l3_path": "data/covlm_bench/l3_vlm_qa_v1/val_000123.json"},
 "l4_cot": {"critical_objects_v2x": "[E1] car 12.3 m ahead, same direction.\n[I2] pedestrian on the far crosswalk, \"visible only from the roadside\"\t(\u2248 25 m).",
  "decision_reasoning": "\nThe lane ahead is clear, so the ego vehicle keeps its speed through the junction.  ",
  "scene_overview": "  A signalised four-way intersection; the roadside camera sees the far crosswalk.\n"},
 "scene_token": "0003",
 "split": "val",
 "token": "000123",
 "trajectory_grounded_infra_role": "context_only"
})";

// The builder's line for it, run as `--l4-dir data/covlm_bench/l4_cot_v1 --target-parts 3`.
constexpr const char* kIndexLine =
    R"({"sample_id": "val_000123", "token": "000123", "split": "val", "scene_token": "0003", )"
    R"("ego_image": "data/V2X-Seq-SPD/vehicle-side/image/000123.jpg", )"
    R"("infra_image": "data/V2X-Seq-SPD/infrastructure-side/image/004567.jpg", )"
    R"("l4_path": "data/covlm_bench/l4_cot_v1/val_000123.json", )"
    R"("l3_path": "data/covlm_bench/l3_vlm_qa_v1/val_000123.json", )"
    R"("target_text": "Part 1 - Scene overview:\nA signalised four-way intersection; the roadside camera sees )"
    R"(the far crosswalk.\n\nPart 2 - V2X-aware critical objects:\n[E1] car 12.3 m ahead, same direction.\n[I2] )"
    R"(pedestrian on the far crosswalk, \"visible only from the roadside\"\t()"
    "\xE2\x89\x88"
    R"( 25 m).\n\nPart 3 - Decision reasoning:\nThe lane ahead is clear, so the ego vehicle keeps its speed )"
    R"(through the junction.\n", "command": "GO_STRAIGHT", )"
    R"("waypoints": [[0.0, 1.5], [0.012, 3.1], [-0.25, 4.75], [1e-05, 6.0], [0.1, 7.333], [0.3, 9.0]], )"
    R"("horizon_sec": 3.0, "critical_object_ids": ["E1", "I2"], "infra_only_critical_ids": ["I2"]})"
    "\n";

TEST(PublicIndex, TheBuildersRowForAKnownL4FileByteForByte) {
  const json l4 = json::parse(kL4File);
  const exports::PublicIndexRow r = exports::public_index_row("val_000123", l4, "data/covlm_bench/l4_cot_v1");
  ASSERT_TRUE(r.missing.empty());
  EXPECT_EQ(exports::python_json_dumps(r.row) + "\n", kIndexLine);
  // Path(dir) / name: a trailing slash, "." and doubled slashes do not show.
  EXPECT_EQ(exports::public_index_row("val_000123", l4, "./data//covlm_bench/l4_cot_v1/").row["l4_path"],
            "data/covlm_bench/l4_cot_v1/val_000123.json");
  EXPECT_TRUE(exports::three_part_problems(r.row["target_text"].get<std::string>()).empty());
}

TEST(PublicIndex, TheBuildersSkipReasons) {
  json l4 = json::parse(kL4File);
  l4["infra_image"] = nullptr;
  l4["gt_action"]["command"] = "UNKNOWN";
  l4["gt_action"]["waypoints"].erase(5);
  EXPECT_EQ(exports::public_index_row("val_000123", l4, "l4").missing,
            (Errors{"infra_image", "6-step waypoints", "command"}));
  l4 = json::parse(kL4File);
  l4["ego_image"] = "";
  EXPECT_EQ(exports::public_index_row("val_000123", l4, "l4").missing, Errors{"ego_image"});
}

TEST(PublicIndex, EmptyPartsAndNoTextStillMakeTheBuildersHeaders) {
  EXPECT_EQ(exports::public_target_text("a", "", ""),
            "Part 1 - Scene overview:\na\n\nPart 2 - V2X-aware critical objects:\n\n\nPart 3 - Decision reasoning:\n");
  json l4 = json::parse(kL4File);
  l4.erase("l4_cot");
  const auto r = exports::public_index_row("val_000123", l4, "l4");
  ASSERT_TRUE(r.missing.empty());
  EXPECT_EQ(exports::three_part_problems(r.row["target_text"].get<std::string>()),
            (Errors{"empty_scene_understanding", "empty_critical_evidence", "empty_decision_reasoning"}));
}

TEST(PublicIndex, PythonFloatReprAndJsonDumps) {
  const std::vector<std::pair<double, const char*>> cases = {
      {0.0, "0.0"},          {-0.0, "-0.0"},         {3.0, "3.0"},           {0.1, "0.1"},
      {12.346, "12.346"},    {-1.25, "-1.25"},       {1e-05, "1e-05"},       {0.0001, "0.0001"},
      {1e16, "1e+16"},       {1e15, "1000000000000000.0"}, {123456.789, "123456.789"}, {2.5e-07, "2.5e-07"},
      {-7.333, "-7.333"},    {1.0 / 3, "0.3333333333333333"}, {5e-324, "5e-324"},
      {1.7976931348623157e308, "1.7976931348623157e+308"}};
  for (const auto& [v, want] : cases) EXPECT_EQ(exports::python_float_repr(v), want) << want;

  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  j["z"] = 1;
  j["a"] = nlohmann::ordered_json::array({true, nullptr, 2.0, "x\x01\x7f/\xE2\x80\xA8"});
  j["e"] = nlohmann::ordered_json::object();
  j["l"] = nlohmann::ordered_json::array();
  EXPECT_EQ(exports::python_json_dumps(j),
            "{\"z\": 1, \"a\": [true, null, 2.0, \"x\\u0001\x7f/\xE2\x80\xA8\"], \"e\": {}, \"l\": []}");
}

TEST(PublicIndex, PythonStripRemovesUnicodeWhitespace) {
  EXPECT_EQ(exports::python_strip("\xC2\xA0 \t text \xE3\x80\x80\n\x1f"), "text");
  EXPECT_EQ(exports::python_strip("\xE2\x80\x8B" "x"), "\xE2\x80\x8B" "x");  // U+200B is not whitespace
  EXPECT_EQ(exports::python_strip(" \n "), "");
}

// parse_three_part_cot's errors, each case worked out from its documented regular expressions.
TEST(ThreePartParser, AcceptsTheBuildersTextAndNamesWhatItRejects) {
  const std::string h1 = "Part 1 - Scene overview:\n", h2 = "Part 2 - V2X-aware critical objects:\n",
                    h3 = "Part 3 - Decision reasoning:\n";
  const std::string ok = h1 + "A road.\n\n" + h2 + "[E1] car.\n\n" + h3 + "Keep going.\n";
  EXPECT_EQ(exports::three_part_problems(ok), Errors{});
  // The text on the header line, as covlm wrote target_text before.
  EXPECT_EQ(exports::three_part_problems("Part 1 - Scene overview: A road.\nPart 2 - V2X-aware critical objects: "
                                         "[E1] car.\nPart 3 - Decision reasoning: Keep going."),
            (Errors{"expected_exactly_one_ordered_part_1_2_3_sequence", "empty_scene_understanding",
                    "empty_critical_evidence", "empty_decision_reasoning"}));
  EXPECT_EQ(exports::three_part_problems(ok + "  command : STOP\n"), Errors{"forbidden_command_field"});
  EXPECT_EQ(exports::three_part_problems(ok + "Waypoints: [[0, 1], [0, 2]]\n"), Errors{"forbidden_waypoint_field"});
  EXPECT_EQ(exports::three_part_problems(h1 + "A road.\n\n" + h2 + "ACTION:\n[E1] car.\n\n" + h3 + "Go.\n"),
            Errors{"forbidden_action_field"});
  EXPECT_EQ(exports::three_part_problems(ok + "\nPart 4 - Action:\nGo.\n"),
            (Errors{"unexpected_or_duplicate_part_header", "forbidden_part4_header"}));
  EXPECT_EQ(exports::three_part_problems(h1 + "A road.\n\n" + h2 + "[E1] car.\n\nPart 3 - Decision reasoning:\n"),
            Errors{"empty_decision_reasoning"});
  EXPECT_EQ(exports::three_part_problems("Sure.\n" + ok), Errors{"unexpected_preamble"});
  EXPECT_EQ(exports::three_part_problems(h1 + "A road.\n\nPart 2 - Objects:\n[E1] car.\n\n" + h3 + "Go.\n"),
            Errors{"unexpected_part_2_label"});
  EXPECT_EQ(exports::three_part_problems(h1 + "A road.\npart 2 of the junction is closed.\n\n" + h2 + "[E1] car.\n\n" +
                                         h3 + "Go.\n"),
            Errors{"unexpected_or_duplicate_part_header"});
  // Words that only start like a header or a field.
  EXPECT_EQ(exports::three_part_problems(h1 + "Partially occluded: a bus.\n\n" + h2 + "[E1] car.\n\n" + h3 +
                                         "Actions: none.\nCommands given: none.\n"),
            Errors{});
  // An en dash is not the header's hyphen: Part 1 is then preamble.
  EXPECT_EQ(exports::three_part_problems("Part 1 \xE2\x80\x93 Scene overview:\nA road.\n\n" + h2 + "[E1] car.\n\n" +
                                         h3 + "Go.\n"),
            (Errors{"unexpected_preamble", "expected_exactly_one_ordered_part_1_2_3_sequence",
                    "empty_scene_understanding", "empty_critical_evidence", "empty_decision_reasoning"}));
  // `\s*` crosses lines, and "03" is the number 3 for one pattern but not a [1-3] for the other.
  EXPECT_EQ(exports::three_part_problems("Part\n1 - Scene overview:\nA road.\n\n" + h2 + "[E1] car.\n\n" + h3 + "Go.\n"),
            Errors{});
  EXPECT_EQ(exports::three_part_problems(h1 + "A road.\n\n" + h2 + "[E1] car.\n\nPart 03 - Decision reasoning:\nGo.\n"),
            (Errors{"expected_exactly_one_ordered_part_1_2_3_sequence", "empty_scene_understanding",
                    "empty_critical_evidence", "empty_decision_reasoning"}));
  // Labels compare lower-cased with whitespace runs as one space.
  EXPECT_EQ(exports::three_part_problems("PART 1 -  Scene   OVERVIEW :\nA road.\n\n" + h2 + "[E1] car.\n\n" + h3 +
                                         "Go.\n"),
            Errors{});
}

// Their structured export (tools/export_unimmv2x_covlm_eval.py) names the matched condition
// `normal`; their loader's canonical_command upper-cases and reads spaces and hyphens as
// underscores before its alias table.
TEST(PublicPredictions, ConditionAndCommandSpellings) {
  EXPECT_EQ(eval::normalize_condition("normal"), "valid");
  EXPECT_EQ(eval::normalize_condition("Normal"), "valid");
  EXPECT_EQ(eval::normalize_condition("valid"), "valid");
  EXPECT_EQ(eval::normalize_condition("blank"), "blank");
  EXPECT_EQ(eval::normalize_condition("shuffled"), "shuffled");
  EXPECT_EQ(eval::normalize_condition("ego-only"), "ego_only");
  EXPECT_EQ(eval::normalize_condition("abnormal"), std::nullopt);

  // CDQA predictions read the same condition names.
  const auto cdqa = eval::parse_cdqa_predictions(
      R"({"sample_id": "val_000001", "condition": "normal", "task": "ego_view_prediction", "answer": "A"})", "p.jsonl");
  ASSERT_TRUE(cdqa.problems.empty()) << eval::describe(cdqa.problems.front());
  ASSERT_EQ(cdqa.rows.size(), 1u);
  EXPECT_EQ(cdqa.rows[0].condition, "valid");

  using eval::CommandClass;
  const std::vector<std::pair<const char*, CommandClass>> aliases = {
      {"STRAIGHT", CommandClass::GoStraight},     {"FORWARD", CommandClass::GoStraight},
      {"KEEP_STRAIGHT", CommandClass::GoStraight}, {"keep straight", CommandClass::GoStraight},
      {"Keep-Straight", CommandClass::GoStraight}, {"LEFT", CommandClass::TurnLeft},
      {"RIGHT", CommandClass::TurnRight},          {"MERGE", CommandClass::LateralShift},
      {"LANE_CHANGE", CommandClass::LateralShift}, {"CHANGE_LANE", CommandClass::LateralShift},
      {"change-lane", CommandClass::LateralShift}, {"BRAKE", CommandClass::Stop},
      {"DECELERATE", CommandClass::SlowDown},      {"GO_STRAIGHT", CommandClass::GoStraight},
      {"slow down", CommandClass::SlowDown},       {"UNKNOWN", CommandClass::Unknown}};
  for (const auto& [text, want] : aliases) EXPECT_EQ(eval::parse_command_class(json(text)), want) << text;
  EXPECT_EQ(eval::parse_command_class(json("KEEP_LEFT")), std::nullopt);
}

TEST(PublicPredictions, TheirStructuredExportScoresAsIs) {
  // Two references of each of two classes; their rows: condition normal, token and sample_id,
  // command logits, an alias. TURN_LEFT is half right, GO_STRAIGHT all right.
  std::string index;
  for (const auto& [sid, cmd] : std::vector<std::pair<std::string, std::string>>{
           {"val_000001", "GO_STRAIGHT"}, {"val_000002", "GO_STRAIGHT"}, {"val_000003", "TURN_LEFT"},
           {"val_000004", "TURN_LEFT"}})
    index += json{{"sample_id", sid}, {"token", sid.substr(4)}, {"split", "val"}, {"command", cmd},
                  {"waypoints", json::parse("[[0,1],[0,2],[0,3],[0,4],[0,5],[0,6]]")}}
                 .dump() +
             "\n";
  const std::string preds =
      R"({"sample_id": "val_000001", "token": "000001", "condition": "normal", "pred_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "gt_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "pred_command": "GO_STRAIGHT", "gt_command": "GO_STRAIGHT", "command_logits": [3.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0]})"
      "\n"
      R"({"sample_id": "val_000002", "token": "000002", "condition": "normal", "pred_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 7.0]], "gt_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "pred_command": "KEEP_STRAIGHT", "gt_command": "GO_STRAIGHT"})"
      "\n"
      R"({"sample_id": "val_000003", "token": "000003", "condition": "normal", "pred_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "gt_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "pred_command": "TURN_LEFT", "gt_command": "TURN_LEFT"})"
      "\n"
      R"({"sample_id": "val_000004", "token": "000004", "condition": "normal", "pred_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "gt_waypoints": [[0.0, 1.0], [0.0, 2.0], [0.0, 3.0], [0.0, 4.0], [0.0, 5.0], [0.0, 6.0]], "pred_command": "CHANGE_LANE", "gt_command": "TURN_LEFT"})"
      "\n";
  const auto refs = eval::parse_cp_references(index, "index.jsonl");
  const auto p = eval::parse_cp_predictions(preds, "structured_predictions.jsonl");
  ASSERT_TRUE(refs.problems.empty());
  ASSERT_TRUE(p.problems.empty()) << eval::describe(p.problems.front());
  const eval::CpReport r = eval::score_cp(refs.rows, p.rows);
  ASSERT_EQ(r.conditions.size(), 1u);
  const json j = eval::to_json(r)["conditions"]["valid"];
  EXPECT_EQ(j["parse_pct"], 100.0);
  EXPECT_EQ(j["gt_mismatches"], 0);
  EXPECT_EQ(j["command_accuracy"], 0.75);
  EXPECT_EQ(j["macro_command_accuracy_present_classes"], 0.75);  // (1 + 0.5) / 2
  EXPECT_EQ(j["macro_command_accuracy_all_classes"], 0.2143);     // (1 + 0.5) / 7, UNKNOWN included
  EXPECT_EQ(j["final_displacement_error"], 0.25);
  EXPECT_EQ(j["waypoint_ADE_each_step"], json::parse("[0.0, 0.0, 0.0, 0.0, 0.0, 0.25]"));
}

// rules-v2 "Object categories in released files", and the loader's vocabulary.
TEST(Categories, SpdClassesMapToThePublicVocabulary) {
  const std::set<std::string> vocabulary = {"car",        "truck",        "bus",     "van",    "pedestrian",
                                            "cyclist",    "bicycle",      "motorcycle", "traffic_cone", "barrier",
                                            "object",     "unknown"};
  const std::vector<std::pair<spd::ObjectClass, const char*>> table = {
      {spd::ObjectClass::Car, "car"},
      {spd::ObjectClass::Truck, "truck"},
      {spd::ObjectClass::Van, "van"},
      {spd::ObjectClass::Bus, "bus"},
      {spd::ObjectClass::Pedestrian, "pedestrian"},
      {spd::ObjectClass::Cyclist, "cyclist"},
      {spd::ObjectClass::Tricyclist, "cyclist"},
      {spd::ObjectClass::Motorcyclist, "motorcycle"},
      {spd::ObjectClass::Barrowlist, "object"},
      {spd::ObjectClass::TrafficCone, "traffic_cone"}};
  ASSERT_EQ(table.size(), static_cast<size_t>(spd::kNumClasses));
  for (const auto& [c, want] : table) {
    EXPECT_EQ(category_name(public_category(c)), want) << spd::class_name(c);
    EXPECT_EQ(category_name(public_category(spd::class_name(c))), want);
  }
  EXPECT_EQ(category_name(public_category("Trafficcone")), "traffic_cone");
  EXPECT_EQ(category_name(public_category("tricyclist")), "cyclist");
  EXPECT_EQ(category_name(public_category("Tram")), "unknown");
  std::set<std::string> names;
  for (auto n : public_category_names()) names.emplace(n);
  EXPECT_EQ(names, vocabulary);
  for (const auto& v : vocabulary) EXPECT_TRUE(parse_category(v)) << v;
  EXPECT_FALSE(parse_category("trafficcone"));
}

}  // namespace
}  // namespace covlm
