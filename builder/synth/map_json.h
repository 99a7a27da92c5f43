// maps/{name}.json in the SPD vector-map layout (format spec §5.7): LANE, JUNCTION, CROSSWALK
// keyed by element id, points as "(x, y)" strings in the world frame.
#pragma once

#include <string>

#include "builder/synth/layout.h"

namespace covlm::synth {

// Lanes: per arm, `lanes_per_direction` inbound and as many outbound lanes from the stop line
// to the arm's end; through the junction, per approach, one straight connector per lane, a left
// turn from the innermost lane and a right turn from the outermost. One JUNCTION, one
// CROSSWALK per arm. Ids are decimal strings; the dump has no indentation.
std::string map_json(const RoadLayout& layout);

// "(x, y)" with each number exactly 13 characters wide ("(2612.34567800, 1700.00000000)"), the
// width DAIR-V2X-Seq maps_merge.py slices at (pt[1:14], pt[-15:-1]); fewer decimals if needed.
std::string map_point_string(double x, double y);

}  // namespace covlm::synth
