// Where an agent goes and how fast: a planar path sampled densely along its arc length, and a
// speed profile of constant-acceleration phases. An agent's pose at time t is the path point at
// the profile's distance s(t); scripted turns are marked on the path so the behaviour at any
// moment is known exactly.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace covlm::synth {

struct PathPoint {
  double s = 0;                  // arc length from the start, metres
  Eigen::Vector2d p{0, 0};       // world xy
  double yaw = 0;                // heading of the tangent, world frame
  bool turning = false;          // inside a scripted turn (an arc of the route)
};

struct PathPose {
  Eigen::Vector2d p{0, 0};
  double yaw = 0;
  bool turning = false;
};

class Path {
 public:
  // Clamped to [0, length()]; positions and headings are interpolated between samples.
  PathPose at(double s) const;
  double length() const { return pts_.empty() ? 0.0 : pts_.back().s; }
  bool empty() const { return pts_.empty(); }
  void push(const Eigen::Vector2d& p, double yaw, bool turning);

 private:
  std::vector<PathPoint> pts_;
};

// Builds a path from primitives, sampled every `step` metres; headings are analytic.
class PathBuilder {
 public:
  PathBuilder(const Eigen::Vector2d& start, double yaw, double step = 0.1);
  PathBuilder& line(double length);
  // Turns by `angle` radians (positive: left, counter-clockwise) on a circle of `radius`.
  PathBuilder& arc(double radius, double angle);
  // Moves `length` metres forward while shifting `lateral` metres to the left (negative:
  // right) along a smoothstep profile: a lane change.
  PathBuilder& shift(double length, double lateral);
  const Eigen::Vector2d& position() const { return cur_; }
  double yaw() const { return yaw_; }
  Path build() const { return path_; }

 private:
  Path path_;
  Eigen::Vector2d cur_;
  double yaw_;
  double step_;
};

// Speed over time: phases of constant acceleration from `v0` at t = 0, speed never below zero
// (a braking phase that would reverse holds the agent at rest) and never above `v_max`. After
// the last phase the speed stays constant.
struct SpeedPhase {
  double duration = 0;  // seconds
  double accel = 0;     // m/s^2
};

struct SpeedProfile {
  double s0 = 0;  // path distance at t = 0
  double v0 = 0;
  double v_max = 1e9;
  std::vector<SpeedPhase> phases;

  double distance(double t) const;  // path distance at time t (t may be negative: extrapolated)
  double speed(double t) const;
};

}  // namespace covlm::synth
