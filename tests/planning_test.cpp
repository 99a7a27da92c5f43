#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "builder/layers/planning.h"
#include "builder/rules.h"

namespace covlm {
namespace {

const Rules& rules() {
  static const Rules r = load_rules(default_rules_path());
  return r;
}

// A track at 10 Hz from a position function (world xy) with yaw along the motion.
template <typename F>
EgoTrack make_track(F pos, int frames, int64_t t0 = 1'600'000'000'000'000) {
  EgoTrack track;
  for (int i = 0; i < frames; ++i) {
    const double t = 0.1 * i;
    const Eigen::Vector2d p = pos(t);
    const Eigen::Vector2d q = pos(t + 0.01);
    const double yaw = std::atan2(q.y() - p.y(), q.x() - p.x());
    track.push_back({t0 + static_cast<int64_t>(i) * 100'000, {geom::rot_z(yaw), {p.x(), p.y(), 1.7}}});
  }
  return track;
}

TEST(Planning, StraightConstantSpeedGivesAnalyticWaypoints) {
  const double v = 8.0, heading = 0.6;
  auto track = make_track([&](double t) {
    return Eigen::Vector2d(2600 + v * t * std::cos(heading), 1700 + v * t * std::sin(heading));
  }, 80);
  const auto target = plan_at(track, track[10], rules().planning);
  ASSERT_TRUE(target.complete);
  for (int i = 0; i < 6; ++i) {
    EXPECT_NEAR(target.waypoints[static_cast<size_t>(i)].x(), 0.0, 0.01);
    EXPECT_NEAR(target.waypoints[static_cast<size_t>(i)].y(), v * 0.5 * (i + 1), 0.01);
  }
  EXPECT_EQ(target.command, Command::GoStraight);
  EXPECT_EQ(target.maneuver, 'A');
  EXPECT_NEAR(target.v0, v, 1e-6);
}

TEST(Planning, RightTurnGivesPositiveLateralAndTurnRight) {
  // A clockwise arc (a right turn for a vehicle heading along +x): radius 15 m at 6 m/s.
  const double r = 15.0, v = 6.0;
  auto track = make_track([&](double t) {
    const double a = v * t / r;
    return Eigen::Vector2d(r * std::sin(a), r * (std::cos(a) - 1.0));
  }, 60);
  const auto target = plan_at(track, track[5], rules().planning);
  ASSERT_TRUE(target.complete);
  for (const auto& w : target.waypoints) EXPECT_GT(w.x(), 0.0);
  EXPECT_EQ(target.command, Command::TurnRight);
  EXPECT_GT(target.psi, 0.35);
}

TEST(Planning, StationaryEgoIsStopAndBrakeFirmly) {
  auto track = make_track([](double) { return Eigen::Vector2d(10, 20); }, 50);
  const auto target = plan_at(track, track[0], rules().planning);
  ASSERT_TRUE(target.complete);
  EXPECT_EQ(target.command, Command::Stop);
  EXPECT_EQ(target.maneuver, 'C');
}

TEST(Planning, DecelerationIsSlowDown) {
  // 10 m/s braking at 2 m/s^2.
  auto track = make_track([](double t) { return Eigen::Vector2d(10 * t - t * t, 0); }, 45);
  const auto target = plan_at(track, track[5], rules().planning);
  ASSERT_TRUE(target.complete);
  EXPECT_EQ(target.command, Command::SlowDown);
  EXPECT_EQ(target.maneuver, 'C');  // dv = -5.0 m/s <= -3: brake firmly
}

TEST(Planning, IncompleteHorizonWhenTrackEndsOrHasAGap) {
  auto track = make_track([](double t) { return Eigen::Vector2d(5 * t, 0); }, 25);  // 2.4 s
  EXPECT_FALSE(plan_at(track, track[0], rules().planning).complete);
  auto gappy = make_track([](double t) { return Eigen::Vector2d(5 * t, 0); }, 60);
  gappy.erase(gappy.begin() + 12, gappy.begin() + 17);  // a 0.6 s gap
  EXPECT_FALSE(has_complete_horizon(gappy, gappy[5].t_us, rules().planning));
  EXPECT_TRUE(has_complete_horizon(gappy, gappy[20].t_us, rules().planning));
}

TEST(Planning, HorizonEndingAt295sIsCompleteAndExtrapolated) {
  auto track = make_track([](double t) { return Eigen::Vector2d(4 * t, 0); }, 31);  // 0..3.0 s
  track.back().t_us -= 50'000;  // last pose at 2.95 s
  track.back().lidar_to_world.t.x() = 4 * 2.95;
  const auto target = plan_at(track, track[0], rules().planning);
  ASSERT_TRUE(target.complete);
  EXPECT_NEAR(target.waypoints[5].y(), 12.0, 0.01);
}

TEST(Planning, CommandAliasesParse) {
  EXPECT_EQ(parse_command("forward"), Command::GoStraight);
  EXPECT_EQ(parse_command("LANE_CHANGE"), Command::LateralShift);
  EXPECT_EQ(parse_command("BRAKE"), Command::Stop);
  EXPECT_EQ(parse_command("TURN_RIGHT"), Command::TurnRight);
  EXPECT_FALSE(parse_command("fly").has_value());
}

TEST(Rules, LoadsDefaultsAndHashes) {
  const Rules& r = rules();
  EXPECT_EQ(r.version, "rules-v3");
  EXPECT_EQ(r.sha256.size(), 64u);
  EXPECT_DOUBLE_EQ(r.evidence.match_radius_m, 3.0);
  EXPECT_EQ(r.l4.part_headings.size(), 3u);
}

}  // namespace
}  // namespace covlm
