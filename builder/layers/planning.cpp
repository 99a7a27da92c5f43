#include "builder/layers/planning.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace covlm {
namespace {

constexpr std::array<std::string_view, 7> kCommandNames = {
    "GO_STRAIGHT", "TURN_LEFT", "TURN_RIGHT", "LATERAL_SHIFT", "STOP", "SLOW_DOWN", "UNKNOWN"};

int64_t seconds_to_us(double s) { return static_cast<int64_t>(std::llround(s * 1e6)); }

}  // namespace

std::string_view command_name(Command c) { return kCommandNames[static_cast<size_t>(c)]; }

std::optional<Command> parse_command(std::string_view s) {
  std::string u(s);
  for (auto& ch : u) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  for (size_t i = 0; i < kCommandNames.size(); ++i)
    if (u == kCommandNames[i]) return static_cast<Command>(i);
  if (u == "STRAIGHT" || u == "FORWARD") return Command::GoStraight;
  if (u == "LEFT") return Command::TurnLeft;
  if (u == "RIGHT") return Command::TurnRight;
  if (u == "MERGE" || u == "LANE_CHANGE") return Command::LateralShift;
  if (u == "BRAKE") return Command::Stop;
  if (u == "DECELERATE") return Command::SlowDown;
  return std::nullopt;
}

std::string_view maneuver_option_text(char letter) {
  switch (letter) {
    case 'A': return "Maintain current speed";
    case 'B': return "Slow down";
    case 'C': return "Brake firmly";
    case 'D': return "Change lane";
    case 'E': return "Accelerate to clear intersection";
    default: return "";
  }
}

std::optional<Eigen::Vector3d> ego_position_at(const EgoTrack& track, int64_t t_us) {
  if (track.empty() || t_us < track.front().t_us || t_us > track.back().t_us) return std::nullopt;
  auto hi = std::lower_bound(track.begin(), track.end(), t_us,
                             [](const EgoPose& p, int64_t t) { return p.t_us < t; });
  if (hi->t_us == t_us) return hi->lidar_to_world.t;
  auto lo = hi - 1;
  const double a = static_cast<double>(t_us - lo->t_us) / static_cast<double>(hi->t_us - lo->t_us);
  return (1.0 - a) * lo->lidar_to_world.t + a * hi->lidar_to_world.t;
}

bool has_complete_horizon(const EgoTrack& track, int64_t t0_us, const PlanningRules& rules) {
  const int64_t end = t0_us + seconds_to_us(rules.waypoint_times_s.back());
  const int64_t last_needed = t0_us + seconds_to_us(rules.horizon_last_frame_min_s);
  const int64_t max_gap = seconds_to_us(rules.horizon_max_gap_s);
  auto it = std::lower_bound(track.begin(), track.end(), t0_us,
                             [](const EgoPose& p, int64_t t) { return p.t_us < t; });
  if (it == track.end() || it->t_us != t0_us) return false;
  if (track.back().t_us < last_needed) return false;
  // Consecutive poses from t0 up to the first pose at or past the horizon's end.
  for (auto next = it + 1; next != track.end(); ++it, ++next) {
    if (next->t_us - it->t_us > max_gap) return false;
    if (next->t_us >= end) break;
  }
  return true;
}

Command command_from_waypoints(const std::array<Eigen::Vector2d, 6>& w, double v0,
                               const CommandRules& r, double step_s) {
  const double x6 = w[5].x();
  const double psi = std::atan2(w[5].x() - w[4].x(), w[5].y() - w[4].y());
  const double v_last = (w[5] - w[4]).norm() / step_s;
  if (w[5].norm() < r.stop_max_final_displacement_m) return Command::Stop;
  if (std::abs(psi) >= r.turn_min_heading_rad && std::abs(x6) >= r.turn_min_lateral_m)
    return x6 > 0 ? Command::TurnRight : Command::TurnLeft;
  if (std::abs(x6) >= r.lateral_shift_min_lateral_m) return Command::LateralShift;
  if (v0 > r.slow_down_min_v0_mps && v_last < r.slow_down_max_ratio * v0) return Command::SlowDown;
  return Command::GoStraight;
}

char maneuver_from_waypoints(const std::array<Eigen::Vector2d, 6>& w, const ManeuverQaRules& r,
                             double step_s) {
  const double v_first = w[0].norm() / step_s;
  const double v_last = (w[5] - w[4]).norm() / step_s;
  const double dv = v_last - v_first;
  if (std::abs(w[5].x()) >= r.change_lane_min_lateral_m) return 'D';
  if (w[5].y() < r.brake_max_forward_m || dv <= r.brake_max_dv_mps) return 'C';
  if (dv <= r.slow_max_dv_mps) return 'B';
  if (dv >= r.accelerate_min_dv_mps) return 'E';
  return 'A';
}

PlanningTarget plan_at(const EgoTrack& track, const EgoPose& key, const PlanningRules& rules) {
  PlanningTarget out;
  if (!has_complete_horizon(track, key.t_us, rules)) return out;
  const geom::Rigid3 world_to_key = key.lidar_to_world.inverse();
  for (size_t i = 0; i < 6; ++i) {
    const auto p = ego_position_at(track, key.t_us + seconds_to_us(rules.waypoint_times_s[i]));
    // A complete horizon guarantees poses up to t0 + 2.95 s; the last waypoint may need
    // t0 + 3.0 s just past the final pose, which we extrapolate from the last two poses.
    Eigen::Vector3d pw;
    if (p) {
      pw = *p;
    } else {
      const auto& a = track[track.size() - 2];
      const auto& b = track.back();
      const double dt = static_cast<double>(b.t_us - a.t_us);
      const double s = static_cast<double>(key.t_us + seconds_to_us(rules.waypoint_times_s[i]) - b.t_us) / dt;
      pw = b.lidar_to_world.t + s * (b.lidar_to_world.t - a.lidar_to_world.t);
    }
    out.waypoints[i] = to_lateral_forward(world_to_key * pw);
  }
  const auto& w = out.waypoints;
  out.v_first = w[0].norm() / rules.step_s;
  out.v_last = (w[5] - w[4]).norm() / rules.step_s;
  out.psi = std::atan2(w[5].x() - w[4].x(), w[5].y() - w[4].y());
  // v0 from the poses over [t0 - 0.5 s, t0]; the earliest pose in that window when the
  // track starts later; v_first when there is no earlier pose at all.
  out.v0 = out.v_first;
  const int64_t t_back = key.t_us - seconds_to_us(rules.v0_window_s);
  std::optional<Eigen::Vector3d> back = ego_position_at(track, t_back);
  int64_t t_from = t_back;
  if (!back && !track.empty() && track.front().t_us < key.t_us) {
    back = track.front().lidar_to_world.t;
    t_from = track.front().t_us;
  }
  if (back) {
    const double dt = static_cast<double>(key.t_us - t_from) * 1e-6;
    if (dt > 0) out.v0 = (key.lidar_to_world.t - *back).head<2>().norm() / dt;
  }
  out.command = command_from_waypoints(w, out.v0, rules.command, rules.step_s);
  out.maneuver = maneuver_from_waypoints(w, rules.maneuver_qa, rules.step_s);
  out.complete = true;
  return out;
}

}  // namespace covlm
