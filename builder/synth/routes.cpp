#include "builder/synth/routes.h"

#include <cmath>
#include <numbers>

namespace covlm::synth {

int exit_arm(int entry_arm, Turn turn) {
  switch (turn) {
    case Turn::Straight: return (entry_arm + 2) % 4;
    case Turn::Right: return (entry_arm + 1) % 4;
    case Turn::Left: return (entry_arm + 3) % 4;
  }
  return (entry_arm + 2) % 4;
}

double lane_offset(const RoadLayout& L, int lane) { return (lane + 0.5) * L.lane_width; }

Path route_path(const RoadLayout& L, const RouteSpec& r) {
  const int exit_lane = r.exit_lane < 0 ? r.lane : r.exit_lane;
  const double d_in = r.lateral >= 0 ? r.lateral : lane_offset(L, r.lane);
  const double d_out = r.lateral >= 0 ? -r.lateral : -lane_offset(L, exit_lane);
  const Eigen::Vector2d start = arm_point(L, r.arm, r.start_s, d_in);
  const double yaw_in = arm_yaw(L, r.arm) + std::numbers::pi;
  PathBuilder b(start, yaw_in);

  // Distance from the centre (on the exit arm) where the route is on the exit lane, heading out.
  double exit_s = 0.0;
  if (r.turn == Turn::Straight) {
    // Straight across: the inbound lane at d_in continues as the outbound lane at -d_in.
    exit_s = 0.0;
    b.line(r.start_s);
  } else {
    // X: where the inbound lane line meets the outbound lane line; the arc of radius R touches
    // both lines R metres from X.
    const double s_x = r.turn == Turn::Right ? -d_out : d_out;  // along the entry arm
    const double R = r.radius > 0 ? r.radius : L.stop_line_offset - s_x;
    const double s_p = s_x + R;
    b.line(r.start_s - s_p);
    b.arc(R, r.turn == Turn::Left ? std::numbers::pi / 2 : -std::numbers::pi / 2);
    // The arc ends R metres past X along the exit arm; X lies d_in from the centre along it.
    exit_s = (r.turn == Turn::Right ? d_in : -d_in) + R;
  }
  // Now on the exit arm at distance exit_s from the centre (for straight routes, at the centre).
  double s_now = exit_s;
  if (r.shift_at > s_now && r.shift_to_lane >= 0 && r.shift_to_lane != exit_lane) {
    b.line(r.shift_at - s_now);
    // Outbound lanes grow outwards, which is to the right of the direction of travel.
    const double lateral = -(r.shift_to_lane - exit_lane) * L.lane_width;
    b.shift(r.shift_length, lateral);
    s_now = r.shift_at + r.shift_length;
  }
  if (r.end_s > s_now) b.line(r.end_s - s_now);
  return b.build();
}

Path straight_path(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d d = b - a;
  PathBuilder pb(a, std::atan2(d.y(), d.x()));
  pb.line(d.norm());
  return pb.build();
}

}  // namespace covlm::synth
