#include "builder/layers/motion_map.h"

#include <algorithm>

namespace covlm {

bool uses_map_rule(const MotionRules& rules) { return !rules.queue_lane_types.empty(); }

MotionState apply_map_rule(MotionState track_state, spd::ObjectClass type, const Eigen::Vector2d& world_xy,
                           const spd::LaneIndex& lanes, const MotionRules& rules) {
  if (track_state != MotionState::Parked) return track_state;
  for (const auto& c : rules.never_queued_classes)
    if (spd::parse_class(c) == type) return track_state;
  for (const spd::LanePolygon* lane : lanes.lanes_at(world_xy))
    if (std::find(rules.queue_lane_types.begin(), rules.queue_lane_types.end(), lane->lane_type) !=
        rules.queue_lane_types.end())
      return MotionState::StoppedAtSignal;
  return track_state;
}

}  // namespace covlm
