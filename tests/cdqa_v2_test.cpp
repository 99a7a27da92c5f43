// rules-v2's CDQA changes: the SHA-256 pick for O_r that is never the nearest roadside-only
// object, fallbacks that never print "[none]", JSON null for answers that do not exist, the
// evidence tier's "moving"; the rule-answer table and the condition table the loader checks.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <functional>

#include "builder/layers/cdqa.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/util/sha256.h"
#include "tests/cdqa_records.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// rules-v2 stays loadable and is tested as written, by its own file (v3 is the default).
const Rules& rules() {
  static const Rules r = load_rules(templates_dir() / "rules-v2.json");
  return r;
}
const TemplateSet& templates() {
  static const TemplateSet t = load_templates(templates_dir());
  return t;
}

using testing::cdqa_frame;
using testing::cdqa_item;
using testing::cdqa_object;

uint64_t rank(const std::string& token) {
  return std::stoull(sha256_hex(cdqa_frame().sample_id + ":" + token).substr(0, 16), nullptr, 16);
}

// Every text of a frame's CDQA: questions, bundles.
std::string all_text(const FrameCdqa& f) {
  std::string s;
  for (const auto& i : f.items) s += i.question_neutral + "\n" + i.question_released + "\n";
  for (const auto& b : f.bundles) s += b.dump() + "\n";
  return s;
}

TEST(CdqaV2, V2AndV1StayLoadable) {
  EXPECT_EQ(rules().version, "rules-v2");
  EXPECT_EQ(rules().cdqa.roadside_slot, RoadsideSlotRule::HashExcludingNearest);
  EXPECT_TRUE(rules().views.enabled);
  EXPECT_EQ(rules().views.pixel_budget, 1048576);
  EXPECT_EQ(rules().decoding.max_new_tokens, 256);
  const Rules v1 = load_rules(templates_dir() / "rules-v1.json");
  EXPECT_EQ(v1.version, "rules-v1");
  EXPECT_EQ(v1.cdqa.roadside_slot, RoadsideSlotRule::Nearest);
  EXPECT_FALSE(v1.views.enabled);
}

TEST(CdqaV2, RulesFileFieldsAreChecked) {
  const fs::path dir = testing::temp_dir("rules-v2-bad");
  json v2 = json::parse(read_file_bytes(templates_dir() / "rules-v2.json"));
  json missing = v2;
  missing["cdqa"].erase("roadside_slot");
  std::ofstream(dir / "missing.json") << missing.dump();
  try {
    load_rules(dir / "missing.json");
    FAIL() << "a v2 file without roadside_slot loaded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cdqa.roadside_slot"), std::string::npos) << e.what();
  }
  json half = json::parse(read_file_bytes(templates_dir() / "rules-v1.json"));
  half["views"] = v2["views"];
  std::ofstream(dir / "half.json") << half.dump();
  EXPECT_THROW(load_rules(dir / "half.json"), std::runtime_error);
}

// Three non-parked roadside-only objects; the coop tokens are chosen so that the nearest one has
// the smallest hash: v1 and a plain hash pick would both ask about the nearest.
TEST(CdqaV2, RoadsideSlotIsTheHashPickAndNeverTheNearest) {
  std::vector<std::string> toks;
  for (int i = 0; i < 20; ++i) toks.push_back("tok-" + std::to_string(i));
  std::sort(toks.begin(), toks.end(), [](const auto& a, const auto& b) { return rank(a) < rank(b); });
  const std::string t_near = toks[0], t_mid = toks[7], t_far = toks[3];
  ASSERT_LT(rank(t_near), rank(t_mid));
  ASSERT_LT(rank(t_near), rank(t_far));
  std::vector<ObjectRecord> objs = {
      cdqa_object(0, SourceView::Both, 0, 10, MotionState::GoingStraight, 8.0),
      cdqa_object(1, SourceView::InfraOnly, 2, 20, MotionState::GoingStraight, 15.0, t_near),  // O2: nearest
      cdqa_object(2, SourceView::InfraOnly, -3, 35, MotionState::MovingSlowly, 36.0, t_mid),   // O3
      cdqa_object(3, SourceView::InfraOnly, 5, 50, MotionState::Turning, 40.0, t_far),          // O4
  };
  const auto f = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules());
  const std::string expected = rank(t_mid) < rank(t_far) ? "O3" : "O4";
  const auto& rd2 = cdqa_item(f, "relative_distance_2");
  ASSERT_EQ(rd2.slot_tokens.size(), 1u);
  EXPECT_EQ(rd2.slot_tokens[0], expected);
  EXPECT_NE(rd2.slot_tokens[0], "O2");
  EXPECT_TRUE(rd2.eligible) << rd2.exclusion_reason;
  // The nearest-distance answer is not printed by the question any more.
  EXPECT_EQ(cdqa_item(f, "nearest_roadside_distance").rule_answer, format_distance(objs[1].distance_m));
  EXPECT_EQ(f.bundles[0]["tasks"][1]["question"], "Will [" + expected + "] be closer/farther in 3s?");
  for (const char* id : {"risk_with_roadside", "risk_without_roadside", "counterfactual_priority", "object_behavior_2"})
    EXPECT_EQ(cdqa_item(f, id).slot_tokens.at(0), expected) << id;
  // v1 asked about the nearest.
  const Rules v1 = load_rules(templates_dir() / "rules-v1.json");
  const auto f1 = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), v1);
  EXPECT_EQ(cdqa_item(f1, "relative_distance_2").slot_tokens.at(0), "O2");
}

TEST(CdqaV2, ASingleCandidateIsAskedAbout) {
  std::vector<ObjectRecord> objs = {
      cdqa_object(0, SourceView::InfraOnly, 0, 8, MotionState::Parked),                   // nearest, parked
      cdqa_object(1, SourceView::InfraOnly, 1, 30, MotionState::GoingStraight, 25.0),  // the only candidate
  };
  const auto f = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules());
  EXPECT_EQ(cdqa_item(f, "relative_distance_2").slot_tokens.at(0), "O2");
  EXPECT_EQ(cdqa_item(f, "relative_distance_2").rule_answer, "Closer");
}

TEST(CdqaV2, FallbacksNeverPrintNone) {
  const PlanningTarget none{};
  // No roadside-only object; only a parked ego-view object; an empty catalog.
  const std::vector<std::vector<ObjectRecord>> frames = {
      {cdqa_object(0, SourceView::Both, 0, 12, MotionState::GoingStraight, 11.0)},
      {cdqa_object(0, SourceView::EgoOnly, 0, 12, MotionState::Parked, 12.0),
       cdqa_object(1, SourceView::InfraOnly, 0, 120, MotionState::Parked, 120.0)},
      {},
  };
  for (size_t i = 0; i < frames.size(); ++i) {
    const auto f = build_frame_cdqa(cdqa_frame(), frames[i], none, templates(), rules());
    const std::string text = all_text(f);
    EXPECT_EQ(text.find("[none]"), std::string::npos) << "frame " << i << ":\n" << text;
    const auto& rd2 = cdqa_item(f, "relative_distance_2");
    EXPECT_FALSE(rd2.eligible);
    EXPECT_EQ(rd2.exclusion_reason.rfind("ungrounded: ", 0), 0u) << rd2.exclusion_reason;
  }
  const auto one = build_frame_cdqa(cdqa_frame(), frames[0], none, templates(), rules());
  // The only object stands in for O_r (ineligible), and its relative distance is still computed.
  EXPECT_EQ(cdqa_item(one, "relative_distance_2").slot_tokens.at(0), "O1");
  EXPECT_EQ(cdqa_item(one, "relative_distance_2").rule_answer, "Roughly the same");
  EXPECT_TRUE(cdqa_item(one, "relative_distance_1").eligible);
  const auto parked = build_frame_cdqa(cdqa_frame(), frames[1], none, templates(), rules());
  EXPECT_FALSE(cdqa_item(parked, "relative_distance_1").eligible);  // O_a fell back to a parked object
  EXPECT_EQ(cdqa_item(parked, "relative_distance_2").slot_tokens.at(0), "O2");
  const auto empty = build_frame_cdqa(cdqa_frame(), frames[2], none, templates(), rules());
  EXPECT_EQ(cdqa_item(empty, "relative_distance_1").question_neutral,
            "Will (no object in this frame) be closer, farther, or at roughly the same distance after three seconds?");
  EXPECT_EQ(empty.bundles[0]["tasks"][0]["question"], "Will (no object in this frame) be closer/farther in 3s?");
  EXPECT_EQ(cdqa_item(empty, "relative_distance_1").exclusion_reason, "ungrounded: the catalog is empty");
}

TEST(CdqaV2, AnswersThatDoNotExistAreJsonNullAndNotDrafted) {
  std::vector<ObjectRecord> objs = {cdqa_object(0, SourceView::Both, 0, 12, MotionState::GoingStraight)};  // no future
  const auto f = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules());
  for (const char* id : {"maneuver_choice", "relative_distance_1"}) {
    const auto& i = cdqa_item(f, id);
    EXPECT_TRUE(i.rule_answer.is_null()) << id << ": " << i.rule_answer.dump();
    EXPECT_FALSE(i.eligible) << id;
    EXPECT_FALSE(i.exclusion_reason.empty()) << id;
    EXPECT_TRUE(is_not_drafted(i)) << id;
  }
  EXPECT_FALSE(is_not_drafted(cdqa_item(f, "object_behavior_1")));  // drafted: null until drafted
  EXPECT_FALSE(is_not_drafted(cdqa_item(f, "nearest_roadside_distance")));
  for (const auto& i : f.items) EXPECT_NE(i.rule_answer, json("null")) << i.template_id;
}

TEST(CdqaV2, EvidenceTierCountsOnlyMovingObjects) {
  // Stopped at a signal within 30 m: not parked (v1: High) and not moving (v2: Low).
  std::vector<ObjectRecord> objs = {cdqa_object(0, SourceView::InfraOnly, 0, 20, MotionState::StoppedAtSignal)};
  const auto f = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules());
  EXPECT_EQ(cdqa_item(f, "scene_evidence_tier").rule_answer, "Low");
  const auto f1 = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), load_rules(templates_dir() / "rules-v1.json"));
  EXPECT_EQ(cdqa_item(f1, "scene_evidence_tier").rule_answer, "High");
  objs[0].motion = MotionState::Turning;
  EXPECT_EQ(cdqa_item(build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules()), "scene_evidence_tier").rule_answer,
            "High");
}

TEST(CdqaV2, EgoOnlyPromptSaysNoRoadsideImage) {
  const auto f = build_frame_cdqa(cdqa_frame(), {}, PlanningTarget{}, templates(), rules());
  ASSERT_EQ(f.bundles.size(), 4u);
  EXPECT_NE(f.bundles[1]["image_note"].get<std::string>().find("No roadside image is given"), std::string::npos);
  // blank and shuffled read as valid does: the text never names the control.
  EXPECT_EQ(f.bundles[2]["image_note"], f.bundles[0]["image_note"]);
  EXPECT_EQ(f.bundles[3]["image_note"], f.bundles[0]["image_note"]);
}

// A copy of the templates folder with one file edited.
fs::path templates_copy(const std::string& name, const std::string& file, const std::function<void(json&)>& edit) {
  const fs::path dir = testing::temp_dir(name);
  for (const char* f : {"cdqa-templates-v1.json", "cdqa-eval-bundle-v1.json"}) fs::copy_file(templates_dir() / f, dir / f);
  json j = json::parse(read_file_bytes(dir / file));
  edit(j);
  std::ofstream(dir / file, std::ios::trunc) << j.dump(1);
  return dir;
}

TEST(CdqaV2, ARuleTemplateWithoutARuleFunctionIsALoadError) {
  const fs::path dir = templates_copy("templates-norule", "cdqa-templates-v1.json", [](json& j) {
    for (auto& t : j["templates"])
      if (t["id"] == "decision_change") t["id"] = "decision_change_v9";
  });
  try {
    load_templates(dir);
    FAIL() << "loaded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("decision_change_v9"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("no rule answer"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(has_rule_answer("nearest_roadside_distance"));
  EXPECT_FALSE(has_rule_answer("object_behavior_1"));
}

TEST(CdqaV2, AnUnknownConditionIsAnError) {
  const fs::path dir = templates_copy("templates-badcond", "cdqa-eval-bundle-v1.json",
                                      [](json& j) { j["conditions"][3] = "shufled"; });
  try {
    load_templates(dir);
    FAIL() << "loaded";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown condition 'shufled'"), std::string::npos) << e.what();
  }
  EXPECT_EQ(parse_condition("ego_only"), Condition::EgoOnly);
  EXPECT_FALSE(parse_condition("shufled"));
  for (const auto& e : kConditionTable) EXPECT_EQ(parse_condition(condition_name(e.condition)), e.condition);
}

}  // namespace
}  // namespace covlm
