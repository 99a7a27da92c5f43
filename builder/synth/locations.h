// The six intersections the generator uses (the yizhuangXX names UniV2X hard-codes), each with
// its own world position, orientation, lane count and roadside rig, cycled over sequences.
#pragma once

#include <string>
#include <vector>

#include "builder/synth/layout.h"

namespace covlm::synth {

struct RoadsideMount {
  int corner = 0;            // the pole stands between arm `corner` and arm `corner + 1`
  double height = 6.5;       // camera height above the ground, metres
  double look_offset = 0.0;  // yaw added to the diagonal towards the junction centre, radians
  double pitch_down = 0.26;  // radians (~15 degrees)
  std::string camera_ip, camera_id, lidar_id;
};

struct Location {
  RoadLayout layout;
  RoadsideMount mount;
};

// All six, in a fixed order (yizhuang06, 08, 09, 10, 13, 16).
const std::vector<Location>& locations();
// The location of the k-th generated sequence (cycled).
const Location& location_for_sequence(int k);

}  // namespace covlm::synth
