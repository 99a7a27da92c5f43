#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "builder/layers/evidence.h"
#include "builder/rules.h"

namespace covlm {
namespace {

const Rules& rules() {
  static const Rules r = load_rules(default_rules_path());
  return r;
}

Track line_track(double vx, double vy, double yaw0, double yaw_rate, int n, int64_t t0 = 0) {
  Track t;
  for (int i = 0; i < n; ++i) {
    const double s = 0.1 * i;
    t.push_back({t0 + i * 100'000, {100 + vx * s, 50 + vy * s}, yaw0 + yaw_rate * s});
  }
  return t;
}

TEST(Evidence, GreedyMatchingUsesEachSideLabelOnce) {
  // Two cooperative boxes 1 m apart and one ego label between them, nearer the second.
  std::vector<Eigen::Vector2d> coop{{0, 0}, {1, 0}, {20, 0}};
  std::vector<Eigen::Vector2d> ego{{0.6, 0}};
  std::vector<Eigen::Vector2d> infra{{0.1, 0}, {1.1, 0}, {23.5, 0}};
  const auto m = match_source_views(coop, ego, infra, 3.0);
  EXPECT_EQ(m[0].view, SourceView::InfraOnly);
  EXPECT_EQ(m[1].view, SourceView::Both);
  EXPECT_EQ(m[1].ego_label, 0);
  EXPECT_EQ(m[0].infra_label, 0);
  EXPECT_EQ(m[1].infra_label, 1);
  EXPECT_EQ(m[2].view, SourceView::Unmatched);  // 3.5 m: outside the radius
  EXPECT_NEAR(m[1].ego_m, 0.4, 1e-12);
}

TEST(Evidence, MatchingRadiusIsInclusive) {
  const auto m = match_source_views({{0, 0}}, {{3.0, 0}}, {}, 3.0);
  EXPECT_EQ(m[0].view, SourceView::EgoOnly);
}

TEST(Evidence, MotionStatesFollowTheRules) {
  const auto& r = rules().evidence.motion;
  const int64_t t0 = 1'500'000;  // the middle of a 3 s track
  EXPECT_EQ(classify_motion(line_track(0, 0, 0, 0, 31), t0, r).state, MotionState::Parked);
  EXPECT_EQ(classify_motion(line_track(8, 0, 0, 0, 31), t0, r).state, MotionState::GoingStraight);
  EXPECT_EQ(classify_motion(line_track(1.2, 0, 0, 0, 31), t0, r).state, MotionState::MovingSlowly);
  EXPECT_EQ(classify_motion(line_track(6, 0, 0, 0.3, 31), t0, r).state, MotionState::Turning);
  // Stopped now but the track moved earlier: a temporary stop, not parking.
  Track stop = line_track(0, 0, 0, 0, 31, 10'000'000);
  Track before = line_track(5, 0, 0, 0, 20, 7'000'000);
  for (auto& o : before) o.pos.x() -= 10;
  stop.insert(stop.begin(), before.begin(), before.end());
  EXPECT_EQ(classify_motion(stop, 11'500'000, r).state, MotionState::StoppedAtSignal);
  // Too few observations in the window.
  EXPECT_EQ(classify_motion(line_track(5, 0, 0, 0, 2), 0, r).state, MotionState::Unknown);
  EXPECT_EQ(classify_motion(Track{}, 0, r).state, MotionState::Unknown);
}

TEST(Evidence, SmoothedSpeedIgnoresJitter) {
  Track t = line_track(0, 0, 0, 0, 31);
  for (size_t i = 0; i < t.size(); ++i) t[i].pos.y() += (i % 2 ? 0.2 : -0.2);  // 4 m/s of jitter path
  const auto m = classify_motion(t, 1'500'000, rules().evidence.motion);
  EXPECT_LT(m.smoothed_speed_mps, 0.5);
  EXPECT_EQ(m.frames_in_window, 31);
  EXPECT_NEAR(m.window_extent_s, 3.0, 1e-9);
}

TEST(Evidence, InstantSpeedFromNeighbours) {
  const Track t = line_track(3, 4, 0, 0, 10);
  EXPECT_NEAR(instant_speed(t, 500'000), 5.0, 1e-9);
  EXPECT_NEAR(instant_speed(t, 0), 5.0, 1e-9);
  EXPECT_NEAR(instant_speed(t, 900'000), 5.0, 1e-9);
  EXPECT_EQ(instant_speed(line_track(3, 4, 0, 0, 1), 0), 0.0);
}

TEST(Evidence, PositionBinsAndHeadings) {
  const auto& r = rules().evidence;
  EXPECT_EQ(position_bin(0, 20, r), "front");
  EXPECT_EQ(position_bin(-3, 20, r), "front_left");
  EXPECT_EQ(position_bin(3, -20, r), "rear_right");
  EXPECT_EQ(position_bin(5, 0, r), "right");
  EXPECT_EQ(position_bin(1, 1, r), "overlap");
  EXPECT_EQ(relative_heading(0.1, 0.0, r), RelativeHeading::Same);
  EXPECT_EQ(relative_heading(std::numbers::pi, 0.0, r), RelativeHeading::Opposite);
  EXPECT_EQ(relative_heading(std::numbers::pi / 2, 0.0, r), RelativeHeading::Crossing);
  EXPECT_EQ(relative_heading(-3.0, 3.0, r), RelativeHeading::Same);  // wraps around pi
}

}  // namespace
}  // namespace covlm
