// Planning targets (paper §3 "Planning targets", Appendix C.1; rules-v1 "Planning targets"):
// six waypoints at 0.5 s in the key frame's ego frame, the six-class command and the
// maneuver-QA reference, all from the recorded ego poses.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include "builder/geometry/rigid.h"
#include "builder/rules.h"

namespace covlm {

enum class Command : int {
  GoStraight = 0, TurnLeft = 1, TurnRight = 2, LateralShift = 3, Stop = 4, SlowDown = 5,
  Unknown = 6
};
std::string_view command_name(Command c);  // "GO_STRAIGHT", ...
// Accepts the names and the aliases the public loader accepts (STRAIGHT, LEFT, BRAKE, ...).
std::optional<Command> parse_command(std::string_view s);

// A: maintain, B: slow down, C: brake firmly, D: change lane, E: accelerate.
std::string_view maneuver_option_text(char letter);

// One vehicle frame's pose: point-cloud time and the vehicle LiDAR -> world transform.
struct EgoPose {
  int64_t t_us = 0;
  geom::Rigid3 lidar_to_world;
};
// A sequence's poses sorted by time, all vehicle frames (not only key frames).
using EgoTrack = std::vector<EgoPose>;

// World position of the LiDAR origin at t, linearly interpolated between the two poses that
// bracket t; nullopt outside the track.
std::optional<Eigen::Vector3d> ego_position_at(const EgoTrack& track, int64_t t_us);

// rules-v1: a pose at or after t0 + 2.95 s and no gap over 0.35 s within (t0, t0 + 3 s].
bool has_complete_horizon(const EgoTrack& track, int64_t t0_us, const PlanningRules& rules);

struct PlanningTarget {
  bool complete = false;
  // [x_lateral (right +), y_forward], metres, at waypoint_times_s. Zero when incomplete.
  // Spelled out: Eigen's default constructor leaves a vector uninitialised, so `{}` did not zero.
  std::array<Eigen::Vector2d, 6> waypoints{Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(),
                                           Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero()};
  double v0 = 0, v_first = 0, v_last = 0, psi = 0;  // m/s, m/s, m/s, rad (right +)
  Command command = Command::Unknown;
  char maneuver = '?';  // 'A'..'E'
};

// `key` is the key frame's pose (its time is t0).
PlanningTarget plan_at(const EgoTrack& track, const EgoPose& key, const PlanningRules& rules);

// The two rules on their own, for tests and for the evaluators.
Command command_from_waypoints(const std::array<Eigen::Vector2d, 6>& w, double v0,
                               const CommandRules& r, double step_s);
char maneuver_from_waypoints(const std::array<Eigen::Vector2d, 6>& w, const ManeuverQaRules& r,
                             double step_s);

// Lidar-frame point -> the waypoint convention [x_lateral = -y, y_forward = x].
inline Eigen::Vector2d to_lateral_forward(const Eigen::Vector3d& p_lidar) {
  return {-p_lidar.y(), p_lidar.x()};
}

}  // namespace covlm
