// rules-v3 "Motion states: parked or queued": where the sequence's intersection has a map, the
// lane an object stands in tells a queue from a parked row. The track rule (rules-v1) decides
// first; this only reconsiders the objects it calls parked.
#pragma once

#include <Eigen/Core>

#include "builder/layers/records.h"
#include "builder/rules.h"
#include "builder/spd/lane_map.h"
#include "builder/spd/types.h"

namespace covlm {

// Whether `rules` has a map rule at all (rules-v3 on).
bool uses_map_rule(const MotionRules& rules);

// `track_state` unless it is parked, the class is not one the map rule leaves alone, and the
// box centre (world xy, the map's frame) lies inside a lane of a queue lane type: then the object
// waits (stopped_at_signal).
MotionState apply_map_rule(MotionState track_state, spd::ObjectClass type, const Eigen::Vector2d& world_xy,
                           const spd::LaneIndex& lanes, const MotionRules& rules);

}  // namespace covlm
