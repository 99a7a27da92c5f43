#include "builder/synth/layout.h"

#include <cmath>
#include <numbers>

namespace covlm::synth {

double arm_yaw(const RoadLayout& L, int arm) { return L.heading + arm * std::numbers::pi / 2.0; }

Eigen::Vector2d arm_direction(const RoadLayout& L, int arm) {
  const double a = arm_yaw(L, arm);
  return {std::cos(a), std::sin(a)};
}

Eigen::Vector2d arm_point(const RoadLayout& L, int arm, double s, double d) {
  const Eigen::Vector2d u = arm_direction(L, arm);
  const Eigen::Vector2d left(-u.y(), u.x());
  return L.center + s * u + d * left;
}

double road_half_width(const RoadLayout& L) { return L.lanes_per_direction * L.lane_width; }

}  // namespace covlm::synth
