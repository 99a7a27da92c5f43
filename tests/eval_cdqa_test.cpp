// CDQA scorer against hand-computed fixtures (paper §5, Appendix C "CDQA accuracy", Appendix D).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "eval/answer_normalize.h"
#include "eval/cdqa_eval.h"

namespace covlm::eval {
namespace {

using json = nlohmann::json;

const std::vector<std::string> kRelOptions = {"A. Closer", "B. Farther", "C. Roughly the same",
                                              "D. Unable to determine"};
const std::vector<std::string> kManeuverOptions = {"A. Maintain current speed", "B. Slow down",
                                                   "C. Brake firmly", "D. Change lane",
                                                   "E. Accelerate to clear intersection"};

std::optional<std::string> opt(const json& answer, const std::vector<std::string>& options = kRelOptions) {
  return normalize_option_answer(answer, parse_options(options));
}

TEST(AnswerNormalize, OptionsMatchByLetterOrText) {
  for (const char* a : {"B", "B.", "(B)", "B)", "b", " b ", "Farther", "farther.", "B. Farther",
                        "b. FARTHER", "(B) Farther", "B: Farther", "\"B\""})
    EXPECT_EQ(opt(a), "farther") << a;
  EXPECT_EQ(opt(json::array({"B"})), "farther");
  EXPECT_EQ(opt("Roughly  the same"), "roughly the same");
  EXPECT_EQ(opt("B. Closer"), std::nullopt);  // letter and text disagree
  EXPECT_EQ(opt("E"), std::nullopt);          // no option E
  EXPECT_EQ(opt("Same"), std::nullopt);       // exact answers only
  EXPECT_EQ(opt(1), std::nullopt);
  EXPECT_EQ(opt(nullptr), std::nullopt);
  EXPECT_EQ(opt("e. accelerate to clear intersection", kManeuverOptions), "accelerate to clear intersection");
  // Options without letters match by text only.
  EXPECT_EQ(opt("yes", {"Yes", "No"}), "yes");
  EXPECT_EQ(opt("A", {"Yes", "No"}), std::nullopt);
  // No options listed: the folded text is the key.
  EXPECT_EQ(opt("High.", {}), "high");
}

TEST(AnswerNormalize, TokenListsAreSets) {
  const std::string k35 = "[O3,O5]";
  EXPECT_EQ(normalize_token_list(json::array({"O3", "O5"})), k35);
  EXPECT_EQ(normalize_token_list(json::array({"O5", "o3", "O3"})), k35);
  EXPECT_EQ(normalize_token_list("[\"O3\", \"O5\"]"), k35);
  EXPECT_EQ(normalize_token_list("O3, O5"), k35);
  EXPECT_EQ(normalize_token_list("[O5]; [O3]"), k35);
  EXPECT_EQ(normalize_token_list("O3 and O5"), k35);
  EXPECT_EQ(normalize_token_list("<O3>, <O5>"), k35);
  EXPECT_EQ(normalize_token_list("[O3]"), "[O3]");
  // Every spelling of the empty list is the empty set.
  for (const json& e : {json::array(), json("[]"), json("none"), json("None."), json("N/A"),
                        json(json::array({"none"}))})
    EXPECT_EQ(normalize_token_list(e), "[]") << e.dump();
  EXPECT_EQ(normalize_token_list(""), std::nullopt);
  EXPECT_EQ(normalize_token_list(nullptr), std::nullopt);
  EXPECT_EQ(normalize_token_list(json::array({json::array({"O3"})})), std::nullopt);
  EXPECT_EQ(normalize_token_list(json::object()), std::nullopt);
}

TEST(AnswerNormalize, DistancesRoundHalfAwayFromZeroOnTheDecimal) {
  EXPECT_EQ(normalize_distance(7.25), "7.3 m");    // binary-exact half: away from zero (printf gives 7.2)
  EXPECT_EQ(normalize_distance("7.25"), "7.3 m");
  EXPECT_EQ(normalize_distance("7.3 m"), "7.3 m");
  EXPECT_EQ(normalize_distance(7.34), "7.3 m");
  EXPECT_EQ(normalize_distance(7.35), "7.4 m");    // 7.35 is 7.3499999999999996447 in binary
  EXPECT_EQ(normalize_distance(7.15), "7.2 m");    // 7.1500000000000003553 in binary
  EXPECT_EQ(normalize_distance(0.05), "0.1 m");
  EXPECT_EQ(normalize_distance(-0.05), "-0.1 m");
  EXPECT_EQ(normalize_distance(-0.04), "0.0 m");   // no negative zero key
  EXPECT_EQ(normalize_distance(7), "7.0 m");
  EXPECT_EQ(normalize_distance("12 m"), "12.0 m");
  EXPECT_EQ(normalize_distance("7.3m"), "7.3 m");
  EXPECT_EQ(normalize_distance("about 7.3 metres"), "7.3 m");
  EXPECT_EQ(normalize_distance("O3 at 7.3 m"), "7.3 m");  // O3 is a token, not a number
  EXPECT_EQ(normalize_distance("7.3e0"), "7.3 m");
  EXPECT_EQ(normalize_distance("2.5e-1"), "0.3 m");
  EXPECT_EQ(normalize_distance(json::array({"7.3 m"})), "7.3 m");
  for (const char* na : {"N/A", "n/a", "NA", "none", "None", "Not applicable", "n.a."})
    EXPECT_EQ(normalize_distance(na), "N/A") << na;
  EXPECT_EQ(normalize_distance("7.3 km"), std::nullopt);
  EXPECT_EQ(normalize_distance("7 or 8 m"), std::nullopt);
  EXPECT_EQ(normalize_distance("7,3 m"), std::nullopt);
  EXPECT_EQ(normalize_distance("far"), std::nullopt);
  EXPECT_EQ(normalize_distance(nullptr), std::nullopt);
  // N/A matches only N/A.
  EXPECT_NE(normalize_distance("0 m"), normalize_distance("N/A"));

  EXPECT_EQ(decimal_to_tenths("7.249999999"), 72);
  EXPECT_EQ(decimal_to_tenths("7.25"), 73);
  EXPECT_EQ(decimal_to_tenths("-7.25"), -73);
  EXPECT_EQ(decimal_to_tenths(".05"), 1);
  EXPECT_EQ(decimal_to_tenths("7."), 70);
  EXPECT_EQ(decimal_to_tenths("0.0049"), 0);
  EXPECT_EQ(decimal_to_tenths("1e2"), 1000);
  EXPECT_EQ(decimal_to_tenths("1e40"), std::nullopt);
  EXPECT_EQ(decimal_to_tenths("7.3m"), std::nullopt);
  EXPECT_EQ(decimal_to_tenths("."), std::nullopt);
}

TEST(AnswerNormalize, ExtractsJsonFromRawText) {
  const auto has_a = [](const json& o) { return o.contains("a"); };
  EXPECT_EQ(extract_json_object("```json\n{\"a\": 1}\n```", has_a), json({{"a", 1}}));
  EXPECT_EQ(extract_json_object("Sure: {\"a\": \"}{\"} hope it helps", has_a), json({{"a", "}{"}}));
  // The wanted object may sit inside another one, or after an unwanted one.
  EXPECT_EQ(extract_json_object("{\"b\": 1} then {\"wrap\": {\"a\": 2}}", has_a), json({{"a", 2}}));
  EXPECT_EQ(extract_json_object("no json here", has_a), std::nullopt);
  EXPECT_EQ(extract_json_object("{\"a\": 1", has_a), std::nullopt);
}

// ---- Fixture: three val frames, one train frame, four conditions ------------------------------
//
// Eligible references: ego_view 2 (s1, s3), roadside_view 2 (s1, s2), maneuver 3, roadside_only 3,
// nearest 3: 13 objective items; prediction group 4, maneuver 3, V2X 6, excl. maneuver 10.

json ref(const std::string& sid, const std::string& task, json answer, bool eligible = true) {
  json r = {{"sample_id", sid}, {"split", sid.substr(0, sid.find('_'))}, {"task", task},
            {"kind", is_objective_task(task) ? "objective" : "diagnostic"}, {"answer", std::move(answer)},
            {"eligible", eligible}, {"exclusion_reason", eligible ? "" : "ungrounded"}};
  if (task == "ego_view_prediction" || task == "roadside_view_prediction") r["options"] = kRelOptions;
  if (task == "maneuver_qa") r["options"] = kManeuverOptions;
  if (task == "roadside_constraint") r["options"] = {"Yes", "No"};
  if (task == "evidence_tier") r["options"] = {"Low", "Medium", "High"};
  return r;
}

std::string references_jsonl() {
  std::vector<json> rows = {
      ref("val_000001", "ego_view_prediction", "Closer"),
      ref("val_000001", "roadside_view_prediction", "Farther"),
      ref("val_000001", "maneuver_qa", "Slow down"),
      ref("val_000001", "roadside_only_objects", json::array({"O3", "O5"})),
      ref("val_000001", "nearest_roadside_distance", "7.3 m"),
      ref("val_000001", "roadside_constraint", "Yes"),
      ref("val_000001", "evidence_tier", "High"),
      ref("val_000002", "ego_view_prediction", "Unable to determine", false),
      ref("val_000002", "roadside_view_prediction", "Closer"),
      ref("val_000002", "maneuver_qa", "Maintain current speed"),
      ref("val_000002", "roadside_only_objects", json::array()),
      ref("val_000002", "nearest_roadside_distance", "N/A"),
      ref("val_000002", "roadside_constraint", "No"),
      ref("val_000002", "evidence_tier", "Low"),
      ref("val_000003", "ego_view_prediction", "Roughly the same"),
      ref("val_000003", "roadside_view_prediction", "Unable to determine", false),
      ref("val_000003", "maneuver_qa", "C"),  // a letter reference resolves to its option
      ref("val_000003", "roadside_only_objects", json::array({"O2"})),
      ref("val_000003", "nearest_roadside_distance", "12.0 m"),
      ref("val_000003", "roadside_constraint", "No"),
      ref("val_000003", "evidence_tier", "Medium"),
      ref("train_000009", "maneuver_qa", "Slow down"),  // another split: left out
  };
  std::string s;
  for (const auto& r : rows) s += r.dump() + "\n";
  return s;
}

json task_row(const std::string& sid, const std::string& cond, const std::string& task, json answer) {
  return {{"sample_id", sid}, {"condition", cond}, {"task", task}, {"answer", std::move(answer)}};
}

std::string predictions_jsonl() {
  std::vector<json> rows;
  // valid: 12 of 13 objective items right (only s3 roadside_only is wrong).
  rows.push_back({{"sample_id", "val_000001"}, {"condition", "valid"},
                  {"answers", {{"ego_view_prediction", "A"},                 // Closer: right
                               {"roadside_view_prediction", "B. Farther"},   // right
                               {"maneuver_qa", "b"},                         // Slow down: right
                               {"roadside_only_objects", "[\"O5\", \"O3\"]"},  // right
                               {"nearest_roadside_distance", 7.25},          // 7.3 m: right
                               {"roadside_constraint", "Yes"},
                               {"evidence_tier", "high"},
                               {"explanation", "not a task"}}}});           // ignored, counted
  rows.push_back(task_row("val_000002", "valid", "ego_view_prediction", "A"));  // ineligible: ignored
  rows.push_back(task_row("val_000002", "valid", "roadside_view_prediction", "Closer."));
  rows.push_back(task_row("val_000002", "valid", "maneuver_qa", "(A)"));
  rows.push_back(task_row("val_000002", "valid", "roadside_only_objects", "none"));  // == []
  rows.push_back(task_row("val_000002", "valid", "nearest_roadside_distance", "n/a"));
  rows.push_back(task_row("val_000002", "valid", "roadside_constraint", "no"));
  rows.push_back(task_row("val_000002", "valid", "evidence_tier", "Medium"));  // wrong
  rows.push_back({{"sample_id", "val_000003"}, {"condition", "valid"},
                  {"response",
                   "Here is my answer:\n```json\n{\"ego_view_prediction\": \"C\", "
                   "\"roadside_view_prediction\": \"A\", \"maneuver_qa\": \"C. Brake firmly\", "
                   "\"roadside_only_objects\": [\"O2\", \"O4\"], \"nearest_roadside_distance\": \"12 m\", "
                   "\"roadside_constraint\": \"No\", \"evidence_tier\": \"Medium\"}\n```"}});
  rows.push_back(task_row("train_000009", "valid", "maneuver_qa", "B"));  // no val reference: extra

  // ego_only: 2 of 13 (s1 roadside_view and maneuver); s2 unparseable, s3 missing.
  rows.push_back({{"sample_id", "val_000001"}, {"condition", "ego-only"},  // condition alias
                  {"answers", {{"ego_view_prediction", "B"},
                               {"roadside_view_prediction", "Farther"},
                               {"maneuver_qa", "Slow down"},
                               {"roadside_only_objects", json::array()},
                               {"nearest_roadside_distance", "N/A"},  // N/A never matches a distance
                               {"roadside_constraint", "No"},
                               {"evidence_tier", "Low"}}}});
  rows.push_back({{"sample_id", "val_000002"}, {"condition", "ego_only"},
                  {"response", "I cannot see the roadside view."}});

  // blank: 4 of 13 (s1 ego_view, roadside_only, nearest 7.34; s3 nearest 12.04).
  rows.push_back(task_row("val_000001", "blank", "ego_view_prediction", "Closer"));
  rows.push_back(task_row("val_000001", "blank", "roadside_view_prediction", "A"));
  rows.push_back(task_row("val_000001", "blank", "maneuver_qa", "E"));
  rows.push_back(task_row("val_000001", "blank", "roadside_only_objects", "O3, O5"));
  rows.push_back(task_row("val_000001", "blank", "nearest_roadside_distance", 7.34));  // 7.3 m: right
  rows.push_back(task_row("val_000001", "blank", "roadside_constraint", "Yes"));
  rows.push_back(task_row("val_000001", "blank", "evidence_tier", "High"));
  rows.push_back({{"sample_id", "val_000002"}, {"condition", "blank"},
                  {"answers", {{"roadside_view_prediction", "B"},
                               {"maneuver_qa", "D"},
                               {"roadside_only_objects", json::array({"O1"})},
                               {"nearest_roadside_distance", "0.0 m"},
                               {"roadside_constraint", "No"},
                               {"evidence_tier", "Low"}}}});
  rows.push_back(task_row("val_000003", "blank", "ego_view_prediction", "D"));
  rows.push_back(task_row("val_000003", "blank", "maneuver_qa", "A"));
  rows.push_back(task_row("val_000003", "blank", "roadside_only_objects", ""));  // unparseable
  rows.push_back(task_row("val_000003", "blank", "nearest_roadside_distance", "about 12.04 metres"));
  // shuffled: no rows at all.
  std::string s;
  for (const auto& r : rows) s += r.dump() + "\n";
  return s;
}

CdqaReport fixture_report() {
  auto refs = parse_cdqa_references(references_jsonl(), "references.jsonl");
  auto preds = parse_cdqa_predictions(predictions_jsonl(), "pred.jsonl");
  EXPECT_TRUE(refs.problems.empty());
  EXPECT_TRUE(preds.problems.empty());
  EXPECT_EQ(preds.ignored_answer_fields, 1);
  return score_cdqa(refs.rows, preds.rows);
}

const CdqaConditionScores& cond(const CdqaReport& r, const std::string& c) {
  for (const auto& cs : r.conditions)
    if (cs.condition == c) return cs;
  throw std::runtime_error("condition not scored: " + c);
}

void expect_score(const TaskScore& s, int correct, int n, int missing, int unparseable, const char* what) {
  EXPECT_EQ(s.correct, correct) << what;
  EXPECT_EQ(s.n, n) << what;
  EXPECT_EQ(s.missing, missing) << what;
  EXPECT_EQ(s.unparseable, unparseable) << what;
}

TEST(CdqaEval, PerTaskAndGroupAccuracy) {
  const CdqaReport r = fixture_report();
  EXPECT_EQ(r.eligible.at("ego_view_prediction"), 2);
  EXPECT_EQ(r.eligible.at("roadside_view_prediction"), 2);
  EXPECT_EQ(r.eligible.at("maneuver_qa"), 3);  // the train row is not counted
  ASSERT_EQ(r.conditions.size(), 3u);
  EXPECT_EQ(r.conditions_without_predictions, std::vector<std::string>{"shuffled"});

  const auto& v = cond(r, "valid");
  expect_score(v.objective.at("ego_view_prediction"), 2, 2, 0, 0, "valid ego");
  expect_score(v.objective.at("roadside_view_prediction"), 2, 2, 0, 0, "valid roadside");
  expect_score(v.objective.at("maneuver_qa"), 3, 3, 0, 0, "valid maneuver");
  expect_score(v.objective.at("roadside_only_objects"), 2, 3, 0, 0, "valid ro");  // s3 adds O4
  expect_score(v.objective.at("nearest_roadside_distance"), 3, 3, 0, 0, "valid nearest");
  expect_score(v.groups.at("overall"), 12, 13, 0, 0, "valid overall");
  expect_score(v.groups.at("prediction"), 4, 4, 0, 0, "valid prediction");
  expect_score(v.groups.at("v2x_evidence"), 5, 6, 0, 0, "valid v2x");
  expect_score(v.groups.at("objective_excluding_maneuver_qa"), 9, 10, 0, 0, "valid excl");
  expect_score(v.diagnostics.at("roadside_constraint"), 3, 3, 0, 0, "valid constraint");
  expect_score(v.diagnostics.at("evidence_tier"), 2, 3, 0, 0, "valid tier");
  EXPECT_EQ(v.extra_predictions, 1);   // train_000009
  EXPECT_EQ(v.ignored_ineligible, 2);  // s2 ego_view, s3 roadside_view
  EXPECT_NEAR(*v.groups.at("overall").acc_pct(), 100.0 * 12 / 13, 1e-12);

  // ego_only: s2's raw text holds no JSON, so its six eligible tasks are unparseable; s3 has no
  // row, so its six eligible tasks are missing.
  const auto& e = cond(r, "ego_only");
  expect_score(e.objective.at("ego_view_prediction"), 0, 2, 1, 0, "ego ego");
  expect_score(e.objective.at("roadside_view_prediction"), 1, 2, 0, 1, "ego roadside");
  expect_score(e.objective.at("maneuver_qa"), 1, 3, 1, 1, "ego maneuver");
  expect_score(e.objective.at("roadside_only_objects"), 0, 3, 1, 1, "ego ro");
  expect_score(e.objective.at("nearest_roadside_distance"), 0, 3, 1, 1, "ego nearest");
  expect_score(e.groups.at("overall"), 2, 13, 4, 4, "ego overall");
  expect_score(e.diagnostics.at("roadside_constraint"), 0, 3, 1, 1, "ego constraint");
  EXPECT_EQ(e.ignored_ineligible, 1);  // the unparseable s2 row also covers s2's ineligible ego_view

  const auto& b = cond(r, "blank");
  expect_score(b.objective.at("ego_view_prediction"), 1, 2, 0, 0, "blank ego");
  expect_score(b.objective.at("roadside_view_prediction"), 0, 2, 0, 0, "blank roadside");
  expect_score(b.objective.at("maneuver_qa"), 0, 3, 0, 0, "blank maneuver");
  expect_score(b.objective.at("roadside_only_objects"), 1, 3, 0, 1, "blank ro");
  expect_score(b.objective.at("nearest_roadside_distance"), 2, 3, 0, 0, "blank nearest");
  expect_score(b.groups.at("overall"), 4, 13, 0, 1, "blank overall");
  expect_score(b.diagnostics.at("evidence_tier"), 2, 3, 1, 0, "blank tier");
}

TEST(CdqaEval, BestAbsentAndDelta) {
  const CdqaReport r = fixture_report();
  // Per group (ego_only vs blank):  overall 2/13 vs 4/13 -> blank; prediction 1/4 vs 1/4 -> tie,
  // ego_only; maneuver 1/3 vs 0/3 -> ego_only; V2X 0/6 vs 3/6 -> blank; excl. 1/10 vs 4/10 -> blank.
  struct Want { const char* group; const char* cond; bool tie; double valid, best; };
  const Want want[] = {
      {"overall", "blank", false, 100.0 * 12 / 13, 100.0 * 4 / 13},
      {"prediction", "ego_only", true, 100.0, 25.0},
      {"maneuver_qa", "ego_only", false, 100.0, 100.0 / 3},
      {"v2x_evidence", "blank", false, 100.0 * 5 / 6, 50.0},
      {"objective_excluding_maneuver_qa", "blank", false, 90.0, 40.0},
  };
  ASSERT_EQ(r.best_absent.size(), 5u);
  for (size_t i = 0; i < 5; ++i) {
    const auto& b = r.best_absent[i];
    EXPECT_EQ(b.group, want[i].group);
    EXPECT_EQ(b.condition, want[i].cond) << b.group;
    EXPECT_EQ(b.tie, want[i].tie) << b.group;
    EXPECT_NEAR(b.valid_pct, want[i].valid, 1e-9) << b.group;
    EXPECT_NEAR(b.best_absent_pct, want[i].best, 1e-9) << b.group;
    EXPECT_NEAR(b.delta_pp, want[i].valid - want[i].best, 1e-9) << b.group;
    EXPECT_FALSE(b.shuffled_pct.has_value());
    EXPECT_EQ(b.compared, (std::vector<std::string>{"ego_only", "blank"}));
  }
  // Overall: Delta = 12/13 - 4/13 = 8/13 = 61.538 pp.
  const json j = to_json(r);
  EXPECT_EQ(j["best_absent"]["overall"]["delta_pp"], 61.538);
  EXPECT_EQ(j["best_absent"]["overall"]["condition"], "blank");
  EXPECT_EQ(j["conditions"]["valid"]["groups"]["overall"]["acc_pct"], 92.308);
  EXPECT_EQ(j["conditions"]["ego_only"]["groups"]["overall"]["acc_pct"], 15.385);
  EXPECT_TRUE(j["best_absent"]["overall"]["shuffled_pct"].is_null());
  EXPECT_EQ(j["conditions_without_predictions"], json::array({"shuffled"}));
  EXPECT_EQ(j["ignored_answer_fields"], 0);  // set by evaluate_cdqa_files, not by score_cdqa
  // Keys are sorted, so the dump is stable.
  EXPECT_EQ(j.dump(), to_json(fixture_report()).dump());

  const std::string md = format_cdqa_markdown(r);
  EXPECT_NE(md.find("| Overall | 92.3 | 30.8 (blank) | - | +61.5 |"), std::string::npos) << md;
  EXPECT_NE(md.find("25.0 (ego_only = blank)"), std::string::npos) << md;
  EXPECT_NE(md.find("| ego_only | 6 | 6 | 0 | 1 |"), std::string::npos) << md;
  EXPECT_NE(md.find("Not scored (no prediction rows): shuffled."), std::string::npos) << md;
}

TEST(CdqaEval, ValidOnlyFileHasNoBestAbsent) {
  auto refs = parse_cdqa_references(references_jsonl(), "references.jsonl");
  auto preds = parse_cdqa_predictions(
      task_row("val_000001", "valid", "maneuver_qa", "B").dump() + "\n", "pred.jsonl");
  const CdqaReport r = score_cdqa(refs.rows, preds.rows);
  ASSERT_EQ(r.conditions.size(), 1u);
  // One right answer; the other 12 eligible objective items are missing and count as wrong.
  expect_score(r.conditions[0].groups.at("overall"), 1, 13, 12, 0, "valid-only overall");
  EXPECT_TRUE(r.best_absent.empty());
}

TEST(CdqaEval, DuplicatePredictionNamesBothLines) {
  auto refs = parse_cdqa_references(references_jsonl(), "references.jsonl");
  const std::string text =
      json({{"sample_id", "val_000001"}, {"condition", "valid"}, {"answers", {{"maneuver_qa", "B"}}}}).dump() +
      "\n" + task_row("val_000002", "valid", "maneuver_qa", "A").dump() + "\n" +
      task_row("val_000001", "valid", "maneuver_qa", "C").dump() + "\n";
  auto preds = parse_cdqa_predictions(text, "pred.jsonl");
  ASSERT_TRUE(preds.problems.empty());
  CdqaOptions o;
  o.predictions_label = "pred.jsonl";
  try {
    score_cdqa(refs.rows, preds.rows, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    ASSERT_EQ(e.problems.size(), 1u);
    EXPECT_EQ(e.problems[0].line, 3);
    EXPECT_STREQ(e.what(),
                 "pred.jsonl:3: field 'task': expected one answer per (sample_id, condition, task); "
                 "line 1 also answers (val_000001, valid, maneuver_qa)");
  }
}

TEST(CdqaEval, BadInputNamesFileLineAndField) {
  const std::string refs =
      ref("val_000001", "maneuver_qa", "Slow down").dump() + "\n" +
      "\n" +                                                                  // blank line: fine
      "{not json\n" +                                                         // line 3
      ref("val_000001", "route_planning", "A").dump() + "\n" +               // line 4: unknown task
      ref("val_000002", "maneuver_qa", "Fly").dump() + "\n" +                // line 5: not an option
      json({{"sample_id", "val_000003"}, {"task", "nearest_roadside_distance"}}).dump() + "\n" +  // 6
      ref("val_000004", "nearest_roadside_distance", "far", false).dump() + "\n";  // ineligible: fine
  const auto r = parse_cdqa_references(refs, "references.jsonl");
  ASSERT_EQ(r.problems.size(), 4u);
  EXPECT_EQ(describe(r.problems[0]), "references.jsonl:3: expected a JSON object (the line is not valid JSON)");
  EXPECT_EQ(r.problems[1].line, 4);
  EXPECT_EQ(r.problems[1].field, "task");
  EXPECT_EQ(describe(r.problems[2]),
            "references.jsonl:5: field 'answer': expected one of the row's options (letter or text)");
  EXPECT_EQ(describe(r.problems[3]), "references.jsonl:6: field 'answer': expected the reference answer");
  EXPECT_EQ(r.rows.size(), 2u);

  const std::string preds = json({{"sample_id", "val_000001"}, {"condition", "roadside"}, {"task", "maneuver_qa"},
                                  {"answer", "B"}}).dump() + "\n" +
                            json({{"sample_id", "val_000001"}, {"condition", "valid"}}).dump() + "\n";
  const auto p = parse_cdqa_predictions(preds, "pred.jsonl");
  ASSERT_EQ(p.problems.size(), 2u);
  EXPECT_EQ(describe(p.problems[0]),
            "pred.jsonl:1: field 'condition': expected one of valid, ego_only, blank, shuffled");
  EXPECT_EQ(p.problems[1].line, 2);
}

TEST(CdqaEval, FilesWrapperReportsPaths) {
  const auto dir = std::filesystem::temp_directory_path() / "covlm_eval_cdqa_test";
  std::filesystem::create_directories(dir / "cdqa_eval");
  const auto refs = dir / kCdqaReferencesPath;
  const auto preds = dir / "pred.jsonl";
  std::ofstream(refs) << references_jsonl();
  std::ofstream(preds) << predictions_jsonl();
  const CdqaReport r = evaluate_cdqa_files(refs, preds);
  EXPECT_EQ(r.ignored_answer_fields, 1);
  EXPECT_EQ(cond(r, "valid").groups.at("overall").correct, 12);

  std::ofstream(preds) << predictions_jsonl() << "[1, 2]\n";
  try {
    evaluate_cdqa_files(refs, preds);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    ASSERT_EQ(e.problems.size(), 1u);
    EXPECT_EQ(e.problems[0].file, preds.string());
    EXPECT_EQ(e.problems[0].expected, "a JSON object, found array");
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace covlm::eval
