// Yaw flips: the release's roadside labels can turn an object's yaw by 180 deg between
// consecutive frames (reported upstream), and a cooperative box taken from them inherits it.
// A flip is not a turn: the motion-state rule asks this function for the heading change.
#pragma once

#include <span>

#include "builder/layers/evidence.h"

namespace covlm {

struct YawChange {
  double deg = 0;  // the heading change over the window, flips removed, in (-180, 180]
  int flips = 0;   // steps read as flips
};

// A step between consecutive observations at most kYawFlipMaxStepS apart that turns the yaw by
// at least kYawFlipMinDeg is a flip, and counts as its change minus 180 deg: no road user turns
// 135 deg in half a second while its path runs on, whereas a real turn, however sharp, shows as
// many small steps and is never explained away.
inline constexpr double kYawFlipMinDeg = 135.0;
inline constexpr double kYawFlipMaxStepS = 0.5;
YawChange yaw_change_without_flips(std::span<const TrackObservation> window);

}  // namespace covlm
