#include "builder/synth/ego_script.h"

#include <array>
#include <cmath>
#include <numbers>
#include <utility>

#include "builder/synth/routes.h"

namespace covlm::synth {
namespace {

constexpr double kForever = 1e9;
constexpr double kStopGap = 1.0;  // the ego stops with its front this far behind the stop line

constexpr std::array<std::pair<Maneuver, std::string_view>, 6> kManeuverNames = {{
    {Maneuver::GoStraight, "GO_STRAIGHT"}, {Maneuver::TurnLeft, "TURN_LEFT"},
    {Maneuver::TurnRight, "TURN_RIGHT"}, {Maneuver::LateralShift, "LATERAL_SHIFT"},
    {Maneuver::Stop, "STOP"}, {Maneuver::SlowDown, "SLOW_DOWN"}}};

constexpr std::array<std::pair<EgoScriptKind, std::string_view>, 6> kScriptNames = {{
    {EgoScriptKind::Auto, "auto"}, {EgoScriptKind::Straight, "straight"},
    {EgoScriptKind::RightTurn, "right-turn"}, {EgoScriptKind::LeftTurn, "left-turn"},
    {EgoScriptKind::StopAndGo, "stop-and-go"}, {EgoScriptKind::LaneChange, "lane-change"}}};

int pick_arm(const std::vector<int>& arms, Rng& rng) {
  if (arms.empty()) return rng.uniform_int(0, 3);
  return arms[static_cast<size_t>(rng.uniform_int(0, static_cast<int>(arms.size()) - 1))];
}

void add(EgoPlan& p, double t0, double t1, Maneuver m, char qa) {
  p.segments.push_back({t0, t1, m, qa});
}

// Straight on at constant speed, changing lane once on the exit arm (GO_STRAIGHT/A,
// LATERAL_SHIFT/D, GO_STRAIGHT/A). The lane change takes 3 s; its segment starts 1 s before it,
// while the heading is still straight, and ends 0.2 s after the last horizon that starts at its
// onset, since a horizon starting mid-change sees the lateral offset shrink in its own frame.
EgoPlan lane_change(const RoadLayout& L, const std::vector<int>& arms, Rng& rng) {
  EgoPlan p;
  p.kind = EgoScriptKind::LaneChange;
  p.arm = pick_arm(arms, rng);
  const double v = rng.uniform(9.5, 11.0);
  const double t_centre = rng.uniform(7.0, 8.0);
  const double t_lc = rng.uniform(11.5, 12.5);
  RouteSpec r;
  r.arm = p.arm;
  r.lane = rng.uniform_int(0, L.lanes_per_direction - 1);
  r.turn = Turn::Straight;
  r.start_s = v * t_centre;
  r.end_s = 220.0;
  r.shift_at = v * (t_lc - t_centre);
  r.shift_length = 3.0 * v;
  r.shift_to_lane = r.lane == 0 ? 1 : r.lane - 1;
  p.path = route_path(L, r);
  p.speed.v0 = v;
  add(p, 0, t_lc - 1.0, Maneuver::GoStraight, 'A');
  add(p, t_lc - 1.0, t_lc + 3.2, Maneuver::LateralShift, 'D');
  add(p, t_lc + 3.2, kForever, Maneuver::GoStraight, 'A');
  p.signal = {p.arm % 2, rng.uniform(11.0, 13.0)};
  return p;
}

// Cruise, brake firmly to a stop at the red light, wait, accelerate away on green
// (GO_STRAIGHT/A, SLOW_DOWN/C, STOP/C, GO_STRAIGHT/E, GO_STRAIGHT/A).
EgoPlan stop_and_go(const RoadLayout& L, const std::vector<int>& arms, Rng& rng, double l) {
  EgoPlan p;
  p.kind = EgoScriptKind::StopAndGo;
  p.arm = pick_arm(arms, rng);
  const double v = rng.uniform(8.5, 9.5);
  const double t_brake = rng.uniform(3.4, 4.0);
  const double a_brake = rng.uniform(1.9, 2.2);
  const double wait = rng.uniform(4.6, 5.4);
  const double a_go = rng.uniform(1.4, 1.7);
  const double v_max = 11.0;
  const double brake_time = v / a_brake;
  const double t_stop = t_brake + brake_time;
  const double t_go = t_stop + wait;
  const double s_stop = L.stop_line_offset + kStopGap + l / 2;
  RouteSpec r;
  r.arm = p.arm;
  r.lane = rng.uniform_int(0, L.lanes_per_direction - 1);
  r.start_s = s_stop + v * t_brake + v * v / (2 * a_brake);
  r.end_s = 220.0;
  p.path = route_path(L, r);
  p.speed.v0 = v;
  p.speed.v_max = v_max;
  p.speed.phases = {{t_brake, 0.0}, {brake_time, -a_brake}, {wait, 0.0}, {60.0, a_go}};
  add(p, 0, t_brake, Maneuver::GoStraight, 'A');
  add(p, t_brake, t_stop, Maneuver::SlowDown, 'C');
  add(p, t_stop, t_go, Maneuver::Stop, 'C');
  add(p, t_go, t_go + v_max / a_go, Maneuver::GoStraight, 'E');
  add(p, t_go + v_max / a_go, kForever, Maneuver::GoStraight, 'A');
  p.signal = {(p.arm + 1) % 2, t_go - rng.uniform(0.8, 1.2)};
  return p;
}

// Cruise, slow down gently, turn at constant speed, accelerate out (GO_STRAIGHT/A,
// SLOW_DOWN/B, TURN_*/D, GO_STRAIGHT/E, GO_STRAIGHT/A). The turn segment starts ~1 s before the
// arc and ends 1.5 s after it, so every 3 s horizon inside it turns by more than 20 degrees; its
// QA letter is D because rules-v1 tests |x6| >= 1.5 m before anything else.
EgoPlan turn(const RoadLayout& L, const std::vector<int>& arms, Rng& rng, bool left) {
  EgoPlan p;
  p.kind = left ? EgoScriptKind::LeftTurn : EgoScriptKind::RightTurn;
  p.arm = pick_arm(arms, rng);
  // The deceleration keeps v_last < 0.7 v0 (SLOW_DOWN) only below ~9.7 m/s at 1 m/s^2.
  const double v1 = rng.uniform(8.5, 9.0);
  const double t_dec = rng.uniform(3.2, 3.6);
  const double a = rng.uniform(1.0, 1.1);
  const double v2 = rng.uniform(4.3, 4.8);
  const double dec_time = (v1 - v2) / a;
  const double t_approach = rng.uniform(0.8, 1.1);
  const double a_out = 1.2, v_out = 10.0;
  RouteSpec r;
  r.arm = p.arm;
  r.turn = left ? Turn::Left : Turn::Right;
  r.lane = left ? 0 : L.lanes_per_direction - 1;
  r.end_s = 220.0;
  const double d_out = lane_offset(L, r.lane);
  const double s_x = left ? -d_out : d_out;  // where the two lane lines cross, on the entry arm
  const double radius = left ? L.stop_line_offset - s_x : rng.uniform(11.0, 12.0);
  r.radius = radius;
  const double s_arc = s_x + radius;
  const double before_arc = v1 * t_dec + (v1 * v1 - v2 * v2) / (2 * a) + v2 * t_approach;
  r.start_s = s_arc + before_arc;
  p.path = route_path(L, r);
  const double arc_time = radius * std::numbers::pi / 2 / v2;
  const double t_arc = t_dec + dec_time + t_approach;
  const double t_arc_end = t_arc + arc_time;
  p.speed.v0 = v1;
  p.speed.v_max = v_out;
  p.speed.phases = {{t_dec, 0.0}, {dec_time, -a}, {t_approach + arc_time, 0.0}, {60.0, a_out}};
  const double t_turn_end = t_arc_end + 1.5;
  const double t_accel_end = t_arc_end + (v_out - v2) / a_out;
  add(p, 0, t_dec, Maneuver::GoStraight, 'A');
  add(p, t_dec, t_dec + dec_time, Maneuver::SlowDown, 'B');
  add(p, t_dec + dec_time, t_turn_end, left ? Maneuver::TurnLeft : Maneuver::TurnRight, 'D');
  add(p, t_turn_end, t_accel_end, Maneuver::GoStraight, 'E');
  add(p, t_accel_end, kForever, Maneuver::GoStraight, 'A');
  p.signal = {p.arm % 2, t_arc_end + rng.uniform(1.5, 3.0)};
  return p;
}

// Straight through at one constant speed; at (near) zero speed the ego waits at a red light.
EgoPlan straight(const RoadLayout& L, const std::vector<int>& arms, Rng& rng, double v, double duration,
                 double l) {
  EgoPlan p;
  p.kind = EgoScriptKind::Straight;
  p.arm = pick_arm(arms, rng);
  RouteSpec r;
  r.arm = p.arm;
  r.lane = rng.uniform_int(0, L.lanes_per_direction - 1);
  r.end_s = 220.0;
  const double s_stop = L.stop_line_offset + kStopGap + l / 2;
  if (v < 1.0 / 3.0) v = 0.0;  // rules-v1 STOP: less than 1 m in 3 s
  r.start_s = std::max(v * duration / 2, s_stop);
  p.path = route_path(L, r);
  p.speed.v0 = v;
  if (v == 0.0) {
    add(p, 0, kForever, Maneuver::Stop, 'C');
    p.signal = {(p.arm + 1) % 2, kForever};
  } else {
    // rules-v1 maneuver QA: "brake firmly" whenever the ego covers less than 2 m in 3 s.
    add(p, 0, kForever, Maneuver::GoStraight, 3.0 * v < 2.0 ? 'C' : 'A');
    const double t_clear = (r.start_s + 25.0) / v;
    p.signal = {p.arm % 2, std::max(t_clear, 0.6 * duration)};
  }
  return p;
}

}  // namespace

std::string_view maneuver_name(Maneuver m) {
  for (const auto& [k, n] : kManeuverNames)
    if (k == m) return n;
  return "GO_STRAIGHT";
}

std::optional<Maneuver> parse_maneuver(std::string_view s) {
  for (const auto& [k, n] : kManeuverNames)
    if (n == s) return k;
  return std::nullopt;
}

std::string_view ego_script_name(EgoScriptKind k) {
  for (const auto& [v, n] : kScriptNames)
    if (v == k) return n;
  return "auto";
}

std::optional<EgoScriptKind> parse_ego_script(std::string_view s) {
  for (const auto& [v, n] : kScriptNames)
    if (n == s) return v;
  return std::nullopt;
}

int EgoPlan::segment_index(double t) const {
  for (size_t i = 0; i < segments.size(); ++i)
    if (t < segments[i].t1) return static_cast<int>(i);
  return static_cast<int>(segments.size()) - 1;
}

const Segment& EgoPlan::segment_at(double t) const {
  return segments[static_cast<size_t>(segment_index(t))];
}

EgoPlan make_ego_plan(EgoScriptKind kind, double straight_speed, const RoadLayout& layout,
                      const std::vector<int>& entry_arms, Rng& rng, double duration) {
  const double l = 4.6;
  switch (kind) {
    case EgoScriptKind::LaneChange: return lane_change(layout, entry_arms, rng);
    case EgoScriptKind::StopAndGo: return stop_and_go(layout, entry_arms, rng, l);
    case EgoScriptKind::LeftTurn: return turn(layout, entry_arms, rng, true);
    case EgoScriptKind::RightTurn: return turn(layout, entry_arms, rng, false);
    case EgoScriptKind::Straight:
    case EgoScriptKind::Auto: break;
  }
  return straight(layout, entry_arms, rng, straight_speed, duration, l);
}

}  // namespace covlm::synth
