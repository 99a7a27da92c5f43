// The map's lanes as polygons (builder/spd/lane_map.h) and rules-v3's map rule for motion states
// (builder/layers/motion_map.h): parsing, point queries, broken maps, and the rule's decisions.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "builder/layers/evidence.h"
#include "builder/layers/motion_map.h"
#include "builder/paths.h"
#include "builder/rules.h"
#include "builder/spd/lane_map.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::ordered_json;
using Vec2 = Eigen::Vector2d;

std::string pt(double x, double y) {
  return "(" + std::to_string(x) + ", " + std::to_string(y) + ")";
}

// A straight lane along +x from x0 to x1, centred on y = yc, `w` wide, sampled every 10 m.
json straight_lane(double x0, double x1, double yc, double w, const char* type) {
  json left = json::array(), right = json::array(), centre = json::array();
  for (double x = x0; x <= x1 + 1e-9; x += 10) {
    left.push_back(pt(x, yc + w / 2));
    right.push_back(pt(x, yc - w / 2));
    centre.push_back(pt(x, yc));
  }
  return {{"left_boundary", left}, {"right_boundary", right}, {"centerline", centre}, {"lane_type", type}};
}

// Two driving lanes along y in [-3.5, 3.5], an emergency lane beside them in [3.5, 6.0], a
// left-turn waiting zone ahead, and a driving lane 5 km away.
json test_map() {
  json lanes = json::object();
  lanes["101"] = straight_lane(0, 100, 1.75, 3.5, "CITY_DRIVING");
  lanes["102"] = straight_lane(0, 100, -1.75, 3.5, "CITY_DRIVING");
  lanes["103"] = straight_lane(0, 100, 4.75, 2.5, "EMERGENCY_LANE");
  lanes["104"] = straight_lane(100, 120, 1.75, 3.5, "LEFT_TURN_WAITING_ZONE");
  lanes["900"] = straight_lane(5000, 5100, 0, 3.5, "CITY_DRIVING");
  return {{"LANE", lanes}, {"JUNCTION", json::object()}, {"CROSSWALK", json::object()}};
}

fs::path write_map(const std::string& name, const std::string& text) {
  const fs::path p = testing::temp_dir("lane-map-" + name) / (name + ".json");
  std::ofstream(p) << text;
  return p;
}

Eigen::AlignedBox2d area(double x0, double y0, double x1, double y1) { return {Vec2(x0, y0), Vec2(x1, y1)}; }

const Rules& v3() {
  static const Rules r = load_rules(templates_dir() / "rules-v3.json");
  return r;
}

TEST(LaneMap, PointStringsSplitOnTheComma) {
  Vec2 p;
  ASSERT_TRUE(spd::parse_map_point("(2612.34567800, 1700.00000000)", p));
  EXPECT_DOUBLE_EQ(p.x(), 2612.345678);
  EXPECT_DOUBLE_EQ(p.y(), 1700.0);
  ASSERT_TRUE(spd::parse_map_point("(  -12.5,    3)", p));  // widths other than 13 characters
  EXPECT_DOUBLE_EQ(p.x(), -12.5);
  EXPECT_DOUBLE_EQ(p.y(), 3.0);
  for (const char* bad : {"(1 2)", "(1, 2, 3)", "1, 2", "(nan, 2)", "(1e999, 2)", "(1, inf)", "(, 2)", "(1x, 2)", ""})
    EXPECT_FALSE(spd::parse_map_point(bad, p)) << bad;
}

TEST(LaneMap, LanesArePolygonsKeptNearTheAreaAndFoundByPoint) {
  const fs::path file = write_map("good", test_map().dump());
  const spd::LaneMap m = spd::read_lane_map(file, "maps/good.json", area(-10, -50, 200, 50));
  ASSERT_TRUE(m.usable()) << spd::to_string(m.problems.front());
  EXPECT_EQ(m.lanes_in_file, 5);
  ASSERT_EQ(m.lanes.size(), 4u);  // lane 900 lies 5 km away
  EXPECT_EQ(m.sha256.size(), 64u);
  // Left boundary then the right one reversed: a closed ring around the lane.
  const auto& ring = m.lanes[0].ring;
  ASSERT_EQ(ring.size(), 22u);
  EXPECT_DOUBLE_EQ(ring.front().y(), 3.5);
  EXPECT_DOUBLE_EQ(ring[11].x(), 100.0);
  EXPECT_DOUBLE_EQ(ring[11].y(), 0.0);
  EXPECT_DOUBLE_EQ(ring.back().x(), 0.0);

  const spd::LaneIndex index(m.lanes);
  EXPECT_EQ(index.size(), 4u);
  const auto ids = [&](Vec2 p) {
    std::string s;
    for (const auto* l : index.lanes_at(p)) s += (s.empty() ? "" : ",") + l->id;
    return s;
  };
  EXPECT_EQ(ids({50, 1}), "101");
  EXPECT_EQ(ids({50, -3}), "102");
  EXPECT_EQ(ids({50, 5}), "103");
  EXPECT_EQ(ids({110, 2}), "104");
  EXPECT_EQ(ids({50, 7}), "");
  EXPECT_EQ(ids({-5, 0}), "");
  EXPECT_EQ(ids({5050, 0}), "");  // not kept
}

TEST(LaneMap, BrokenMapsNameTheFileAndTheLane) {
  const auto problems_of = [](const std::string& name, const std::string& text) {
    const spd::LaneMap m = spd::read_lane_map(write_map(name, text), "maps/" + name + ".json", area(-10, -50, 200, 50));
    EXPECT_FALSE(m.usable()) << name;
    std::string s;
    for (const auto& p : m.problems) s += spd::to_string(p) + "\n";
    return s;
  };
  json one_point = test_map();
  one_point["LANE"]["102"]["right_boundary"] = json::array({pt(0, -3.5)});
  EXPECT_NE(problems_of("short", one_point.dump()).find("maps/short.json: field 'LANE.102.right_boundary': expected at least two points, found 1"),
            std::string::npos);
  json non_finite = test_map();
  non_finite["LANE"]["103"]["left_boundary"][2] = "(nan, 6.0)";
  EXPECT_NE(problems_of("nan", non_finite.dump()).find("maps/nan.json: field 'LANE.103.left_boundary[2]': expected a point string"),
            std::string::npos);
  json no_type = test_map();
  no_type["LANE"]["101"].erase("lane_type");
  EXPECT_NE(problems_of("type", no_type.dump()).find("field 'LANE.101.lane_type'"), std::string::npos);
  EXPECT_NE(problems_of("syntax", "{\"LANE\": {\"1\": [").find("maps/syntax.json"), std::string::npos);
  EXPECT_NE(problems_of("nolane", "{\"JUNCTION\": {}}").find("field 'LANE': required key missing"), std::string::npos);
  const spd::LaneMap missing = spd::read_lane_map("/nonexistent/x.json", "maps/x.json", area(0, 0, 1, 1));
  ASSERT_FALSE(missing.usable());
  EXPECT_EQ(spd::to_string(missing.problems.front()), "maps/x.json: missing (no map file for this intersection_loc)");
}

TEST(MotionMapRule, QueueInALaneParkedRowOnTheKerb) {
  const spd::LaneMap m = spd::read_lane_map(write_map("rule", test_map().dump()), "maps/rule.json", area(-10, -50, 200, 50));
  const spd::LaneIndex lanes(m.lanes);
  const auto& r = v3().evidence.motion;
  ASSERT_TRUE(uses_map_rule(r));
  using spd::ObjectClass;
  const auto state = [&](ObjectClass c, Vec2 p, MotionState s = MotionState::Parked) {
    return apply_map_rule(s, c, p, lanes, r);
  };
  EXPECT_EQ(state(ObjectClass::Car, {30, 1.5}), MotionState::StoppedAtSignal);    // waiting in a driving lane
  EXPECT_EQ(state(ObjectClass::Bus, {110, 1.0}), MotionState::StoppedAtSignal);   // in the left-turn waiting zone
  EXPECT_EQ(state(ObjectClass::Cyclist, {30, -2}), MotionState::StoppedAtSignal);
  EXPECT_EQ(state(ObjectClass::Car, {30, 5.0}), MotionState::Parked);             // emergency lane
  EXPECT_EQ(state(ObjectClass::Van, {30, 8.0}), MotionState::Parked);             // beyond every lane
  EXPECT_EQ(state(ObjectClass::Pedestrian, {30, 1.5}), MotionState::Parked);      // never queued
  EXPECT_EQ(state(ObjectClass::TrafficCone, {30, 1.5}), MotionState::Parked);     // a cone stays parked
  EXPECT_EQ(state(ObjectClass::Car, {30, 1.5}, MotionState::MovingSlowly), MotionState::MovingSlowly);
  EXPECT_EQ(state(ObjectClass::Car, {30, 5.0}, MotionState::StoppedAtSignal), MotionState::StoppedAtSignal);
}

TEST(MotionMapRule, AShortWindowAtATrackEndIsNotMotionFromJitter) {
  // A parked car's last three labels before it leaves both views, 0.1 s apart, jittering by
  // 0.3 m: 1.5 m/s over the window, within label noise of standing still.
  Track t;
  for (int i = 0; i < 20; ++i) t.push_back({i * 100'000, {100.0, 50.0}, 0.0});
  t[17].pos.x() += 0.15;
  t[19].pos.x() -= 0.15;
  const int64_t t0 = 3'200'000;  // the window [1.7 s, 4.7 s] holds the last three
  const auto v2 = load_rules(templates_dir() / "rules-v2.json").evidence.motion;
  const MotionResult before = classify_motion(t, t0, v2);
  EXPECT_EQ(before.frames_in_window, 3);
  EXPECT_NEAR(before.smoothed_speed_mps, 1.5, 1e-9);
  EXPECT_EQ(before.state, MotionState::MovingSlowly);
  EXPECT_EQ(classify_motion(t, t0, v3().evidence.motion).state, MotionState::Parked);
  // Over a whole window the speed decides as before: 2 m/s is moving slowly.
  Track slow;
  for (int i = 0; i < 31; ++i) slow.push_back({i * 100'000, {100.0 + 0.2 * i, 50.0}, 0.0});
  EXPECT_EQ(classify_motion(slow, 1'500'000, v3().evidence.motion).state, MotionState::MovingSlowly);
}

TEST(MotionMapRule, TheRulesFieldsComeWithRulesV3) {
  const auto& r = v3().evidence.motion;
  EXPECT_EQ(r.queue_lane_types, (std::vector<std::string>{"CITY_DRIVING", "LEFT_TURN_WAITING_ZONE", "ROUNDABOUT"}));
  EXPECT_FALSE(uses_map_rule(load_rules(templates_dir() / "rules-v2.json").evidence.motion));
  EXPECT_FALSE(uses_map_rule(load_rules(templates_dir() / "rules-v1.json").evidence.motion));

  const auto variant = [](const std::string& name, const char* base, auto edit) {
    std::ifstream in(templates_dir() / base);
    json j = json::parse(in);
    edit(j);
    const fs::path p = testing::temp_dir("rules-" + name) / "rules.json";
    std::ofstream(p) << j.dump(2);
    return p;
  };
  const auto message = [](const fs::path& p) {
    try {
      load_rules(p);
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("loaded");
  };
  EXPECT_NE(message(variant("v2-with-map", "rules-v2.json", [](json& j) {
              j["evidence"]["motion"]["queue_lane_types"] = json::array({"CITY_DRIVING"});
            })).find("field 'evidence.motion.queue_lane_types': not a rules-v2 field"),
            std::string::npos);
  EXPECT_NE(message(variant("v3-without", "rules-v3.json", [](json& j) {
              j["evidence"]["motion"].erase("never_queued_classes");
            })).find("field 'evidence.motion.never_queued_classes': missing"),
            std::string::npos);
  EXPECT_NE(message(variant("v3-bad-class", "rules-v3.json", [](json& j) {
              j["evidence"]["motion"]["never_queued_classes"] = json::array({"Walker"});
            })).find("unknown SPD class 'Walker'"),
            std::string::npos);
  EXPECT_NE(message(variant("v3-no-lanes", "rules-v3.json", [](json& j) {
              j["evidence"]["motion"]["queue_lane_types"] = json::array();
            })).find("expected at least one lane type"),
            std::string::npos);
}

}  // namespace
}  // namespace covlm
