#include <gtest/gtest.h>

#include "builder/checks/checks.h"

namespace covlm::checks {
namespace {

const Rules& rules() {
  static const Rules r = load_rules(default_rules_path());
  return r;
}

ObjectTable table() {
  return {{"E1", {"both", "front"}}, {"E2", {"ego_only", "front_left"}}, {"I1", {"infra_only", "rear_right"}}};
}

DraftText l4(const std::string& overview, const std::string& objects, const std::string& reasoning) {
  return {"L4",
          {{"scene_overview", overview}, {"critical_objects_v2x", objects}, {"decision_reasoning", reasoning}},
          {"scene_overview", "critical_objects_v2x", "decision_reasoning"}};
}

bool has(const std::vector<Failure>& f, Check c) {
  return std::any_of(f.begin(), f.end(), [&](const Failure& x) { return x.check == c; });
}

TEST(Checks, CleanDraftPasses) {
  const auto d = l4("Clear day, dry road, light traffic.",
                    "[E1] is a car ahead at 12.0 m. [I1] is a cyclist behind on the right, seen only from the roadside.",
                    "The ego keeps its lane; [I1] matters only if the ego turns right.");
  EXPECT_TRUE(run_checks(d, table(), rules()).empty());
}

TEST(Checks, SchemaWantsEveryField) {
  auto d = l4("ok", "  ", "ok");
  d.fields.erase("decision_reasoning");
  const auto f = check_schema(d);
  EXPECT_EQ(f.size(), 2u);
}

TEST(Checks, DirectionContradictionIsCaught) {
  const auto f = check_direction(l4("x", "[I1] approaches from the left.", "[E2] is on the left ahead."), table());
  ASSERT_EQ(f.size(), 1u);
  EXPECT_NE(f[0].message.find("[I1]"), std::string::npos);
  // Turning words are about motion, not position.
  EXPECT_TRUE(check_direction(l4("x", "[I1] is turning left.", "y"), table()).empty());
  // Two objects in one clause: not judged.
  EXPECT_TRUE(check_direction(l4("x", "[E1] and [I1] are on the left.", "y"), table()).empty());
}

TEST(Checks, ObjectSourceConsistency) {
  const auto f = check_object_source(l4("x", "[E3] is a truck. [E1] and [I1].", "[I2] is hidden; [E1]"), table());
  EXPECT_EQ(f.size(), 2u);  // E3 and I2 do not exist
  ObjectTable t = table();
  t["I1"].source = "both";  // an I-id whose object the ego sees
  EXPECT_EQ(check_object_source(l4("x", "[I1] crosses.", "y"), t).size(), 1u);
}

TEST(Checks, StructuredTargetsAndFutureLeaks) {
  const auto d = l4("x", "y", "Keep lane.\nCommand: GO_STRAIGHT\nWaypoints: [0.0, 4.5], [0.1, 9.0]");
  const auto f = run_checks(d, table(), rules());
  EXPECT_TRUE(has(f, Check::TargetSeparation));
  EXPECT_TRUE(has(f, Check::FutureExclusion));
  EXPECT_TRUE(has(check_future_exclusion(l4("per the ground truth", "y", "z"), rules()), Check::FutureExclusion));
  EXPECT_TRUE(has(check_future_exclusion(l4("the GT path", "y", "z"), rules()), Check::FutureExclusion));
  EXPECT_FALSE(has(check_future_exclusion(l4("a GTI car; gentle", "y", "z"), rules()), Check::FutureExclusion));
  EXPECT_TRUE(has(check_target_separation(l4("Part 4 - Plan", "y", "z"), rules()), Check::TargetSeparation));
}

}  // namespace
}  // namespace covlm::checks
