// The road scene the generator simulates and the renderer draws: one signalised four-arm
// intersection per location, in the world frame (metres, z up, ground at z = 0).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace covlm::synth {

struct RoadLayout {
  std::string name = "yizhuang06";     // intersection_loc and maps/{name}.json
  Eigen::Vector2d center{2600.0, 1700.0};  // world xy of the intersection centre
  double heading = 0.0;                // world yaw of arm 0's outward direction; arms at +k*pi/2
  int lanes_per_direction = 2;
  double lane_width = 3.5;
  double arm_length = 160.0;           // from the centre to the end of each arm
  double stop_line_offset = 14.0;      // centre to each arm's stop line
  double crosswalk_offset = 10.0;      // centre to the middle of each arm's crosswalk
  double crosswalk_width = 4.0;
  double sidewalk_width = 4.0;
};

// World xy of a point given in arm coordinates: `s` metres out from the centre along arm `arm`
// (0..3), `d` metres to the left of the arm's outward direction.
Eigen::Vector2d arm_point(const RoadLayout& L, int arm, double s, double d);
// Unit outward direction of an arm, and its world yaw.
Eigen::Vector2d arm_direction(const RoadLayout& L, int arm);
double arm_yaw(const RoadLayout& L, int arm);
double road_half_width(const RoadLayout& L);  // lanes_per_direction * lane_width

}  // namespace covlm::synth
