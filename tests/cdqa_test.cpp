#include <gtest/gtest.h>

#include "builder/layers/cdqa.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "tests/cdqa_records.h"

namespace covlm {
namespace {

const Rules& rules() {
  static const Rules r = load_rules(default_rules_path());
  return r;
}
// The tests below that state v1's slot and fallback answers run on the v1 file, which stays
// loadable; rules-v2's changes are tested in cdqa_v2_test.cpp.
const Rules& rules_v1() {
  static const Rules r = load_rules(templates_dir() / "rules-v1.json");
  return r;
}
const TemplateSet& templates() {
  static const TemplateSet t = load_templates(templates_dir());
  return t;
}

using testing::cdqa_frame;
using testing::cdqa_item;
using testing::cdqa_object;

PlanningTarget straight_plan(double v) {
  PlanningTarget p;
  p.complete = true;
  for (int i = 0; i < 6; ++i) p.waypoints[static_cast<size_t>(i)] = {0.0, v * 0.5 * (i + 1)};
  p.v_first = p.v_last = p.v0 = v;
  p.command = Command::GoStraight;
  p.maneuver = 'A';
  return p;
}

TEST(Templates, CatalogHasThePapersShape) {
  const auto& t = templates();
  EXPECT_EQ(t.templates.size(), 16u);
  EXPECT_EQ(t.tasks.size(), 7u);
  EXPECT_EQ(t.conditions, (std::vector<Condition>{Condition::Valid, Condition::EgoOnly, Condition::Blank,
                                                  Condition::Shuffled}));
  EXPECT_EQ(t.rule_computed_count(), kPaperCatalog.rule_computed);
  EXPECT_EQ(t.scored_count(), kPaperCatalog.scored);
  EXPECT_EQ(t.diagnostic_count(), kPaperCatalog.diagnostic);
  EXPECT_EQ(t.templates_sha256.size(), 64u);
}

TEST(Cdqa, CatalogOrdersByDistanceAndNumbersReleasedIds) {
  std::vector<ObjectRecord> objs = {
      cdqa_object(0, SourceView::InfraOnly, 0, 30, MotionState::GoingStraight),
      cdqa_object(1, SourceView::Both, 2, 10, MotionState::GoingStraight),
      cdqa_object(2, SourceView::Unmatched, 0, 5, MotionState::GoingStraight),   // not in the catalog
      cdqa_object(3, SourceView::EgoOnly, 0, 20, MotionState::Parked),
      cdqa_object(4, SourceView::InfraOnly, 0, 200, MotionState::GoingStraight),  // beyond 150 m
  };
  const auto cat = build_catalog(cdqa_frame().sample_id, objs, rules_v1().cdqa);  // v1/v2: tokens by distance
  ASSERT_EQ(cat.size(), 3u);
  EXPECT_EQ(cat[0].token, "O1");
  EXPECT_EQ(cat[0].object_index, 1);
  EXPECT_EQ(cat[0].released_id, "E1");
  EXPECT_EQ(cat[1].released_id, "E2");
  EXPECT_EQ(cat[2].released_id, "I1");
}

TEST(Cdqa, RuleAnswersForAFrame) {
  std::vector<ObjectRecord> objs = {
      cdqa_object(0, SourceView::EgoOnly, 0, 12, MotionState::Parked),                    // O1 parked: not queried
      cdqa_object(1, SourceView::Both, 1, 20, MotionState::GoingStraight, 10.0),          // O2 = O_a, closer
      cdqa_object(2, SourceView::InfraOnly, 1.5, 25, MotionState::MovingSlowly, 25.5),    // O3 = O_b, same
      cdqa_object(3, SourceView::InfraOnly, -30, 40, MotionState::GoingStraight),         // O4
  };
  const auto f = build_frame_cdqa(cdqa_frame(), objs, straight_plan(8), templates(), rules_v1());
  ASSERT_EQ(f.items.size(), 16u);
  EXPECT_EQ(cdqa_item(f, "relative_distance_1").rule_answer, "Closer");
  EXPECT_EQ(cdqa_item(f, "relative_distance_1").question_neutral,
            "Will [O2] be closer, farther, or at roughly the same distance after three seconds?");
  EXPECT_EQ(cdqa_item(f, "relative_distance_1").question_released.find("[E2]") != std::string::npos, true);
  EXPECT_EQ(cdqa_item(f, "relative_distance_2").rule_answer, "Roughly the same");
  EXPECT_TRUE(cdqa_item(f, "relative_distance_2").eligible);
  EXPECT_EQ(cdqa_item(f, "roadside_only_identities").rule_answer, nlohmann::json({"O3", "O4"}));
  EXPECT_EQ(cdqa_item(f, "nearest_roadside_distance").rule_answer, format_distance(objs[2].distance_m));
  EXPECT_EQ(cdqa_item(f, "maneuver_choice").rule_answer, "Maintain current speed");
  EXPECT_EQ(cdqa_item(f, "scene_evidence_tier").rule_answer, "High");
  EXPECT_EQ(cdqa_item(f, "decision_change").rule_answer, "Yes");  // O3 is 1.5 m off the straight path
  EXPECT_EQ(cdqa_item(f, "critical_roadside_object").rule_answer["token"], "O3");
  EXPECT_TRUE(cdqa_item(f, "object_behavior_1").rule_answer.is_null());
  ASSERT_EQ(f.bundles.size(), 4u);
  EXPECT_EQ(f.bundles[0]["roadside_image"]["kind"], "paired");
  EXPECT_EQ(f.bundles[1]["roadside_image"]["kind"], "none");
  EXPECT_EQ(f.bundles[2]["tasks"].size(), 7u);
  EXPECT_EQ(f.bundles[0]["tasks"][0]["question"], "Will [O2] be closer/farther in 3s?");
  EXPECT_EQ(f.bundles[0]["catalog"].size(), 4u);
}

TEST(Cdqa, FrameWithoutRoadsideOnlyObjects) {
  std::vector<ObjectRecord> objs = {cdqa_object(0, SourceView::Both, 0, 12, MotionState::GoingStraight)};
  const auto f = build_frame_cdqa(cdqa_frame(), objs, PlanningTarget{}, templates(), rules_v1());
  EXPECT_EQ(cdqa_item(f, "roadside_only_identities").rule_answer, nlohmann::json::array());
  EXPECT_EQ(cdqa_item(f, "nearest_roadside_distance").rule_answer, "N/A");
  EXPECT_EQ(cdqa_item(f, "scene_evidence_tier").rule_answer, "Low");
  EXPECT_EQ(cdqa_item(f, "decision_change").rule_answer, "No");
  const auto& rd2 = cdqa_item(f, "relative_distance_2");
  EXPECT_FALSE(rd2.eligible);
  EXPECT_NE(rd2.exclusion_reason.find("ungrounded"), std::string::npos);
  EXPECT_EQ(rd2.question_neutral.find("[none]") != std::string::npos, true);
  // No future observation of O_a: excluded with the reason; no horizon: maneuver excluded.
  const auto& rd1 = cdqa_item(f, "relative_distance_1");
  EXPECT_FALSE(rd1.eligible);
  EXPECT_EQ(rd1.rule_answer, "Unable to determine");
  EXPECT_NE(rd1.exclusion_reason.find("future"), std::string::npos);
  EXPECT_FALSE(cdqa_item(f, "maneuver_choice").eligible);
  EXPECT_TRUE(cdqa_item(f, "roadside_only_identities").eligible);
}

TEST(Cdqa, RelativeDistanceMargin) {
  const auto& r = rules().cdqa;
  EXPECT_EQ(relative_distance_answer(10, 9.1, r), "Roughly the same");  // margin 1 m
  EXPECT_EQ(relative_distance_answer(10, 8.9, r), "Closer");
  EXPECT_EQ(relative_distance_answer(100, 104, r), "Roughly the same");  // margin 5 m
  EXPECT_EQ(relative_distance_answer(100, 106, r), "Farther");
}

}  // namespace
}  // namespace covlm
