#include "builder/synth/actor.h"

#include <array>
#include <utility>

namespace covlm::synth {
namespace {
constexpr std::array<std::pair<Behaviour, std::string_view>, 5> kNames = {{
    {Behaviour::Parked, "parked"}, {Behaviour::StoppedAtSignal, "stopped_at_signal"},
    {Behaviour::GoingStraight, "going_straight"}, {Behaviour::MovingSlowly, "moving_slowly"},
    {Behaviour::Turning, "turning"}}};

// The rules-v1 motion-state thresholds, applied to the scripted (exact) motion.
constexpr double kStoppedSpeed = 0.5;
constexpr double kSlowSpeed = 2.5;
}  // namespace

std::string_view behaviour_name(Behaviour b) {
  for (const auto& [k, n] : kNames)
    if (k == b) return n;
  return "parked";
}

std::optional<Behaviour> parse_behaviour(std::string_view s) {
  for (const auto& [k, n] : kNames)
    if (n == s) return k;
  return std::nullopt;
}

bool exists_at(const Actor& a, double t) { return t >= a.t_begin && t <= a.t_end; }

ActorState state_at(const Actor& a, double t) {
  ActorState st;
  const PathPose pose = a.path.at(a.parked ? a.speed.s0 : a.speed.distance(t));
  st.p = pose.p;
  st.yaw = pose.yaw;
  st.speed = a.parked ? 0.0 : a.speed.speed(t);
  if (a.parked) st.behaviour = Behaviour::Parked;
  else if (st.speed < kStoppedSpeed) st.behaviour = Behaviour::StoppedAtSignal;
  else if (pose.turning) st.behaviour = Behaviour::Turning;
  else if (st.speed < kSlowSpeed) st.behaviour = Behaviour::MovingSlowly;
  else st.behaviour = Behaviour::GoingStraight;
  return st;
}

}  // namespace covlm::synth
