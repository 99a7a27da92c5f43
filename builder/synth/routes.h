// Routes through a four-arm junction with right-hand traffic (RoadLayout convention: inbound
// lanes at d > 0 of an arm, outbound lanes at d < 0, lane 0 next to the centre line). A route
// runs in along one arm, goes straight or turns on a circular arc, and out along another arm,
// optionally with a lane change; its arc samples are marked `turning`.
#pragma once

#include "builder/synth/layout.h"
#include "builder/synth/path.h"

namespace covlm::synth {

enum class Turn { Straight, Left, Right };

// Straight: the opposite arm; right: arm + 1; left: arm + 3.
int exit_arm(int entry_arm, Turn turn);
// |d| of lane k's centre line (the same on the inbound and outbound side).
double lane_offset(const RoadLayout& L, int lane);

struct RouteSpec {
  int arm = 0;             // entry arm
  int lane = 0;            // inbound lane
  Turn turn = Turn::Straight;
  int exit_lane = -1;      // outbound lane after the junction; -1: the same index as `lane`
  double start_s = 150.0;  // distance of the start from the centre, on the entry arm
  double end_s = 150.0;    // distance of the end from the centre, on the exit arm
  double radius = 0.0;     // turn radius; 0: the arc starts at the stop line
  // Optional lane change on the exit arm: starting `shift_at` metres from the centre, over
  // `shift_length` metres, to lane `shift_to_lane`.
  double shift_at = -1.0, shift_length = 30.0;
  int shift_to_lane = -1;
  // If >= 0: |d| of the route on both arms instead of the lane centres (bicycles keep to the
  // road edge). Straight routes only.
  double lateral = -1.0;
};

Path route_path(const RoadLayout& L, const RouteSpec& spec);

// A straight walk or ride on the ground from `a` to `b` (world xy).
Path straight_path(const Eigen::Vector2d& a, const Eigen::Vector2d& b);

}  // namespace covlm::synth
