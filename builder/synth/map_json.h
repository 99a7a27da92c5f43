// maps/{name}.json in the SPD vector-map layout (format spec §5.7): LANE, JUNCTION, CROSSWALK
// keyed by element id, points as "(x, y)" strings in the world frame.
#pragma once

#include <string>

#include "builder/synth/layout.h"

namespace covlm::synth {

std::string map_json(const RoadLayout& layout);

}  // namespace covlm::synth
