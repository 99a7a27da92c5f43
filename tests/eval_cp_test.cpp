// CP scorer against hand-computed fixtures (paper §5 CP tables, Appendix C "Trajectory metrics",
// "Command metrics", "Zero-shot output scoring").
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "eval/cp_eval.h"

namespace covlm::eval {
namespace {

using json = nlohmann::json;

// Waypoints f(t) for t = 1..6 (the six steps).
template <class F>
json path(F f) {
  json w = json::array();
  for (int t = 1; t <= 6; ++t) w.push_back(f(t));
  return w;
}
json straight() { return path([](int t) { return json::array({0, t}); }); }  // |G_t| = t
json left() { return path([](int t) { return json::array({-0.6 * t, 0.8 * t}); }); }  // |L_t| = t
json zeros() { return path([](int) { return json::array({0, 0}); }); }

json index_row(const std::string& sid, const std::string& command, json waypoints) {
  const std::string split = sid.substr(0, sid.find('_'));
  return {{"sample_id", sid}, {"token", sid.substr(sid.find('_') + 1)}, {"split", split},
          {"scene_token", "seq_01"}, {"ego_image", "e.jpg"}, {"infra_image", "i.jpg"},
          {"l4_path", "l4.json"}, {"l3_path", "l3.json"}, {"target_text", ""}, {"command", command},
          {"waypoints", std::move(waypoints)}, {"horizon_sec", 3.0},
          {"critical_object_ids", json::array()}, {"infra_only_critical_ids", json::array()}};
}

// References: three GO_STRAIGHT, one TURN_LEFT, one STOP (classes present: 3); TURN_RIGHT,
// LATERAL_SHIFT and SLOW_DOWN are absent from the references; one train row is left out.
std::string index_jsonl() {
  std::string s;
  for (const auto& r : {index_row("val_000001", "GO_STRAIGHT", straight()),
                        index_row("val_000002", "GO_STRAIGHT", straight()),
                        index_row("val_000003", "GO_STRAIGHT", straight()),
                        index_row("val_000004", "TURN_LEFT", left()),
                        index_row("val_000005", "STOP", zeros()),
                        index_row("train_000009", "GO_STRAIGHT", straight())})
    s += r.dump() + "\n";
  return s;
}

json structured(const std::string& sid, json command, json waypoints) {
  return {{"sample_id", sid}, {"token", sid.substr(4)}, {"split", "val"}, {"pred_command", std::move(command)},
          {"pred_waypoints", std::move(waypoints)}};
}
json raw(const std::string& sid, const std::string& text, const std::string& condition) {
  return {{"sample_id", sid}, {"text", text}, {"condition", condition}};
}
std::string fenced(const std::string& command, const json& waypoints) {
  return "```json\n" + json({{"command", command}, {"waypoints", waypoints}}).dump() + "\n```";
}

std::string predictions_jsonl() {
  std::vector<json> rows;
  // valid (rows without condition). Per-sample error at every step t:
  //   s1: [3, t+4] vs [0, t] -> 5;  s2: exact -> 0;  s3: five waypoints -> unparseable, zeros -> t;
  //   s4: missing -> zeros -> t;  s5: [0, -1] vs [0, 0] -> 1 (no clipping of a backward point).
  //   L2(t) = (5 + 0 + t + t + 1) / 5 = (6 + 2t) / 5: 1.6, 2.0, 2.4, 2.8, 3.2, 3.6 (FDE 3.6).
  //   Commands: s1 right (alias STRAIGHT); s2 TURN_LEFT wrong; s3, s4 UNKNOWN; s5 SLOW_DOWN (id 5)
  //   wrong. Acc 1/5 = 0.2. Bal over the present classes: (1/3 + 0 + 0) / 3 = 1/9; STOP is never
  //   predicted and still counts with recall 0. Parse 3/5 = 60 %.
  json r1 = structured("val_000001", "STRAIGHT", path([](int t) { return json::array({3, t + 4}); }));
  r1["gt_command"] = "TURN_RIGHT";  // disagrees with the index: counted as a gt mismatch
  r1["gt_waypoints"] = straight();
  rows.push_back(r1);
  rows.push_back({{"sample_id", "val_000002"}, {"response", fenced("TURN_LEFT", straight())}});
  json five = straight();
  five.erase(five.size() - 1);
  rows.push_back({{"sample_id", "val_000003"}, {"text", fenced("GO_STRAIGHT", five)}});
  json r5 = structured("val_000005", 5, path([](int) { return json::array({0, -1}); }));
  r5["gt_command"] = 4;
  r5["gt_waypoints"] = zeros();
  r5["condition"] = "valid";
  rows.push_back(r5);
  rows.push_back(structured("val_000099", "STOP", zeros()));  // no reference: extra

  // blank. Errors: b1 no JSON -> zeros -> t;  b2 exact -> 0;  b3 unknown command -> zeros -> t;
  //   b4 exact -> 0;  b5 string coordinates -> unparseable, zeros vs zeros -> 0.
  //   L2(t) = 2t / 5: 0.4, 0.8, 1.2, 1.6, 2.0, 2.4; delta FDE = 2.4 - 3.6 = -1.2.
  //   Commands: b2, b4 right -> 2/5; Bal (1/3 + 1 + 0) / 3 = 4/9. Parse 2/5 = 40 %.
  rows.push_back(raw("val_000001", "I will go straight.", "blank"));
  rows.push_back(raw("val_000002",
                     "Sure! {\"command\": \"go straight\", \"waypoints\": " + straight().dump() + "} Done.",
                     "blank"));
  rows.push_back(raw("val_000003", fenced("ACCELERATE", straight()), "blank"));
  json b4 = structured("val_000004", "LEFT", left());
  b4["condition"] = "blank";
  rows.push_back(b4);
  json b5 = structured("val_000005", "BRAKE", path([](int) { return json::array({"0", "0"}); }));
  b5["condition"] = "Blank";
  rows.push_back(b5);
  std::string s;
  for (const auto& r : rows) s += r.dump() + "\n";
  return s;
}

CpReport fixture_report() {
  auto refs = parse_cp_references(index_jsonl(), "index.jsonl");
  auto preds = parse_cp_predictions(predictions_jsonl(), "pred.jsonl");
  EXPECT_TRUE(refs.problems.empty());
  EXPECT_TRUE(preds.problems.empty());
  return score_cp(refs.rows, preds.rows);
}

TEST(CpParse, CommandsAndWaypoints) {
  EXPECT_EQ(parse_command_class("GO_STRAIGHT"), CommandClass::GoStraight);
  EXPECT_EQ(parse_command_class("forward"), CommandClass::GoStraight);
  EXPECT_EQ(parse_command_class("Go straight"), CommandClass::GoStraight);
  EXPECT_EQ(parse_command_class("lane-change"), CommandClass::LateralShift);
  EXPECT_EQ(parse_command_class("MERGE"), CommandClass::LateralShift);
  EXPECT_EQ(parse_command_class("decelerate"), CommandClass::SlowDown);
  EXPECT_EQ(parse_command_class("BRAKE"), CommandClass::Stop);
  EXPECT_EQ(parse_command_class(2), CommandClass::TurnRight);
  EXPECT_EQ(parse_command_class(3.0), CommandClass::LateralShift);
  EXPECT_EQ(parse_command_class("1"), CommandClass::TurnLeft);
  EXPECT_EQ(parse_command_class(6), CommandClass::Unknown);
  EXPECT_EQ(parse_command_class(7), std::nullopt);
  EXPECT_EQ(parse_command_class(2.5), std::nullopt);
  EXPECT_EQ(parse_command_class("ACCELERATE"), std::nullopt);
  EXPECT_EQ(parse_command_class(true), std::nullopt);

  EXPECT_TRUE(parse_waypoints(straight()));
  json three_d = path([](int t) { return json::array({0, t, 0}); });
  EXPECT_FALSE(parse_waypoints(three_d));
  EXPECT_FALSE(parse_waypoints(path([](int) { return json::array({true, 1}); })));
  json seven = straight();
  seven.push_back({0, 7});
  EXPECT_FALSE(parse_waypoints(seven));

  // An UNKNOWN command is not a supported command: the whole answer is unparseable.
  const ParsedPlan u = parse_plan_fields("UNKNOWN", straight());
  EXPECT_FALSE(u.parsed);
  EXPECT_FALSE(u.command_ok);
  EXPECT_TRUE(u.waypoints_ok);
  EXPECT_EQ(u.command, CommandClass::Unknown);
  EXPECT_EQ(u.waypoints[5][1], 0.0);  // zeros, not the given waypoints

  const ParsedPlan p = parse_plan_text("Answer:\n```json\n{\"Command\": \"TURN_LEFT\", \"Waypoints\": " +
                                       left().dump() + "}\n```\n");
  EXPECT_TRUE(p.parsed);
  EXPECT_EQ(p.command, CommandClass::TurnLeft);
  EXPECT_DOUBLE_EQ(p.waypoints[5][0], -3.6);
  EXPECT_FALSE(parse_plan_text("GO_STRAIGHT [[0,1]]").json_found);
}

TEST(CpEval, PerStepL2CommandsAndParse) {
  const CpReport r = fixture_report();
  EXPECT_EQ(r.n_references, 5);
  ASSERT_EQ(r.conditions.size(), 2u);
  const auto& v = r.conditions[0];
  EXPECT_EQ(v.condition, "valid");
  const double want_valid[6] = {1.6, 2.0, 2.4, 2.8, 3.2, 3.6};  // per step; a running mean would give 1.8 at 1.0 s
  for (int t = 0; t < 6; ++t) EXPECT_NEAR(v.l2_m[t], want_valid[t], 1e-12) << t;
  EXPECT_EQ(v.command_correct, 1);
  EXPECT_NEAR(v.command_accuracy, 0.2, 1e-12);
  EXPECT_NEAR(v.balanced_accuracy, 1.0 / 9, 1e-12);
  EXPECT_EQ(v.parsed, 3);
  EXPECT_NEAR(v.parse_pct(), 60.0, 1e-12);
  EXPECT_EQ(v.missing, 1);
  EXPECT_EQ(v.no_json, 0);
  EXPECT_EQ(v.command_unparsed, 1);    // s4 (missing); s3's command parsed
  EXPECT_EQ(v.waypoints_unparsed, 2);  // s3, s4
  EXPECT_EQ(v.extra_predictions, 1);
  EXPECT_EQ(v.gt_mismatches, 1);
  EXPECT_EQ(v.gt_mismatch_examples, std::vector<std::string>{"val_000001"});
  EXPECT_EQ(v.per_class[4].n, 1);  // STOP: present, never predicted, recall 0
  EXPECT_EQ(v.per_class[4].predicted, 0);
  EXPECT_EQ(v.per_class[5].n, 0);  // SLOW_DOWN: predicted but absent from the references
  EXPECT_EQ(v.per_class[5].predicted, 1);
  EXPECT_EQ(v.predicted_unknown, 2);
  EXPECT_EQ(v.confusion[0][1], 1);  // GO_STRAIGHT predicted TURN_LEFT
  EXPECT_EQ(v.confusion[0][6], 1);  // GO_STRAIGHT predicted UNKNOWN
  EXPECT_EQ(v.confusion[4][5], 1);  // STOP predicted SLOW_DOWN

  const auto& b = r.conditions[1];
  EXPECT_EQ(b.condition, "blank");
  for (int t = 0; t < 6; ++t) EXPECT_NEAR(b.l2_m[t], 0.4 * (t + 1), 1e-12) << t;
  EXPECT_NEAR(b.command_accuracy, 0.4, 1e-12);
  EXPECT_NEAR(b.balanced_accuracy, 4.0 / 9, 1e-12);
  EXPECT_EQ(b.parsed, 2);
  EXPECT_EQ(b.no_json, 1);
  EXPECT_EQ(b.command_unparsed, 2);    // b1 (no JSON), b3 (ACCELERATE)
  EXPECT_EQ(b.waypoints_unparsed, 2);  // b1, b5
  EXPECT_EQ(b.missing, 0);
}

TEST(CpEval, JsonHasPublicKeysAndMarkdownTheTable) {
  const json j = to_json(fixture_report());
  const json& v = j["conditions"]["valid"];
  EXPECT_EQ(v["waypoint_ADE_each_step"], json::array({1.6, 2.0, 2.4, 2.8, 3.2, 3.6}));
  EXPECT_EQ(v["final_displacement_error"], 3.6);
  EXPECT_EQ(v["command_accuracy"], 0.2);
  EXPECT_EQ(v["macro_command_accuracy_present_classes"], 0.1111);
  EXPECT_EQ(v["macro_command_accuracy_all_classes"], 0.0476);  // (1/3 + 0 + 0) / 7
  EXPECT_EQ(j["conditions"]["blank"]["macro_command_accuracy_all_classes"], 0.1905);  // (1/3 + 1 + 0) / 7
  EXPECT_EQ(v["parse_pct"], 60.0);
  EXPECT_EQ(v["l2_m"]["1.0s"], 2.0);
  EXPECT_TRUE(v["per_class"]["TURN_RIGHT"]["recall"].is_null());
  EXPECT_EQ(v["per_class"]["STOP"]["recall"], 0.0);
  EXPECT_FALSE(v.contains("delta_fde_vs_valid_m"));
  EXPECT_EQ(j["conditions"]["blank"]["delta_fde_vs_valid_m"], -1.2);
  EXPECT_EQ(j["classes_present"], json::array({"GO_STRAIGHT", "TURN_LEFT", "STOP"}));
  EXPECT_EQ(j.dump(), to_json(fixture_report()).dump());

  const std::string md = format_cp_markdown(fixture_report());
  EXPECT_NE(md.find("| valid | 1.600 | 2.000 | 2.400 | 2.800 | 3.200 | 3.600 | Ref. | 0.2000 | 0.1111 | 60.0 |"),
            std::string::npos) << md;
  EXPECT_NE(md.find("| blank | 0.400 | 0.800 | 1.200 | 1.600 | 2.000 | 2.400 | -1.200 | 0.4000 | 0.4444 | 40.0 |"),
            std::string::npos) << md;
  EXPECT_NE(md.find("| STOP | 1 | 0.0000 (0) | 0.0000 (0) |"), std::string::npos) << md;
}

TEST(CpEval, DuplicatePredictionNamesBothLines) {
  auto refs = parse_cp_references(index_jsonl(), "index.jsonl");
  const std::string text = structured("val_000001", "STOP", zeros()).dump() + "\n" +
                           structured("val_000002", "STOP", zeros()).dump() + "\n" +
                           raw("val_000001", "{}", "valid").dump() + "\n";
  auto preds = parse_cp_predictions(text, "pred.jsonl");
  CpOptions o;
  o.predictions_label = "pred.jsonl";
  try {
    score_cp(refs.rows, preds.rows, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(),
                 "pred.jsonl:3: field 'sample_id': expected one prediction per (sample_id, condition); "
                 "line 1 also predicts (val_000001, valid)");
  }
}

TEST(CpEval, BadIndexAndPredictionRows) {
  json five = straight();
  five.erase(five.size() - 1);
  const std::string index = index_row("val_000001", "UNKNOWN", straight()).dump() + "\n" +
                            index_row("val_000002", "GO_STRAIGHT", five).dump() + "\n" +
                            json({{"command", "STOP"}, {"waypoints", zeros()}}).dump() + "\n" +
                            index_row("val_000004", "LEFT", left()).dump() + "\n";
  const auto r = parse_cp_references(index, "index.jsonl");
  ASSERT_EQ(r.problems.size(), 3u);
  EXPECT_EQ(r.problems[0].line, 1);
  EXPECT_EQ(r.problems[0].field, "command");
  EXPECT_EQ(describe(r.problems[1]),
            "index.jsonl:2: field 'waypoints': expected six [x_lateral, y_forward] pairs of finite numbers");
  EXPECT_EQ(describe(r.problems[2]),
            "index.jsonl:3: field 'sample_id': expected a non-empty string (or split and token)");
  ASSERT_EQ(r.rows.size(), 1u);
  EXPECT_EQ(r.rows[0].command, CommandClass::TurnLeft);  // alias

  const std::string preds = json({{"sample_id", "val_000001"}}).dump() + "\n" +
                            json({{"sample_id", "val_000001"}, {"text", 3}}).dump() + "\n" +
                            raw("val_000001", "{}", "night").dump() + "\n" +
                            json({{"split", "val"}, {"token", "000004"}, {"pred_command", "LEFT"},
                                  {"pred_waypoints", left()}}).dump() + "\n";
  const auto p = parse_cp_predictions(preds, "pred.jsonl");
  ASSERT_EQ(p.problems.size(), 3u);
  EXPECT_EQ(describe(p.problems[0]),
            "pred.jsonl:1: expected a structured row (pred_command, pred_waypoints) or a raw row (text or response)");
  EXPECT_EQ(describe(p.problems[1]), "pred.jsonl:2: field 'text': expected a string (the raw model text)");
  EXPECT_EQ(p.problems[2].field, "condition");
  ASSERT_EQ(p.rows.size(), 1u);
  EXPECT_EQ(p.rows[0].sample_id, "val_000004");  // from split + token
}

TEST(CpEval, FilesWrapperAndEmptySplit) {
  const auto dir = std::filesystem::temp_directory_path() / "covlm_eval_cp_test";
  std::filesystem::create_directories(dir);
  const auto index = dir / kCpIndexPath;
  const auto preds = dir / "pred.jsonl";
  std::ofstream(index) << index_jsonl();
  std::ofstream(preds) << predictions_jsonl();
  EXPECT_NEAR(evaluate_cp_files(index, preds).conditions[0].l2_m[5], 3.6, 1e-12);
  CpOptions test_split;
  test_split.split = "test";
  try {
    evaluate_cp_files(index, preds, test_split);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(describe(e.problems.at(0)),
              index.string() + ": field 'split': expected at least one index row in split \"test\"");
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace covlm::eval
