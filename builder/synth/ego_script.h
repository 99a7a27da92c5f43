// The ego vehicle's scripted drive: a route through the junction, a speed profile, and the
// scripted maneuver segments (each with one rules-v1 command and one maneuver-QA letter). The
// segments are long and strong enough that the rules-v1 command rule, applied to any 3 s
// horizon lying inside one segment, gives that segment's command (checked by the tests).
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "builder/synth/layout.h"
#include "builder/synth/path.h"
#include "builder/util/rng.h"
#include "builder/synth/signal.h"

namespace covlm::synth {

// The six commands of rules-v1, with their ids.
enum class Maneuver : int {
  GoStraight = 0, TurnLeft = 1, TurnRight = 2, LateralShift = 3, Stop = 4, SlowDown = 5
};
std::string_view maneuver_name(Maneuver m);  // "GO_STRAIGHT", ...
std::optional<Maneuver> parse_maneuver(std::string_view s);

struct Segment {
  double t0 = 0, t1 = 0;  // seconds from the sequence start; [t0, t1)
  Maneuver maneuver = Maneuver::GoStraight;
  char qa = 'A';          // A maintain, B slow down, C brake firmly, D change lane, E accelerate
};

enum class EgoScriptKind { Auto, Straight, RightTurn, LeftTurn, StopAndGo, LaneChange };
std::string_view ego_script_name(EgoScriptKind k);  // "auto", "straight", "right-turn", ...
std::optional<EgoScriptKind> parse_ego_script(std::string_view s);

struct EgoPlan {
  EgoScriptKind kind = EgoScriptKind::Straight;  // never Auto once made
  int arm = 0;                                   // entry arm
  Path path;
  SpeedProfile speed;
  std::vector<Segment> segments;  // contiguous, covering [0, +inf)
  SignalPlan signal;              // chosen to fit the script (the ego stops only at a red)
  double l = 4.6, w = 1.85, h = 1.5;

  const Segment& segment_at(double t) const;
  int segment_index(double t) const;
};

// `kind` Auto is resolved by the caller (it cycles over sequences). `straight_speed` is used by
// Straight only. The entry arm is drawn from `entry_arms` (any arm if empty). `duration` is the
// sequence length in seconds.
EgoPlan make_ego_plan(EgoScriptKind kind, double straight_speed, const RoadLayout& layout,
                      const std::vector<int>& entry_arms, Rng& rng, double duration);

}  // namespace covlm::synth
