// A scripted scene agent (and the ego body): class, size, path, speed profile, lifetime, and
// the behaviour it is performing at any moment, in the rules-v1 motion-state vocabulary.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "builder/spd/types.h"
#include "builder/synth/path.h"

namespace covlm::synth {

enum class Behaviour { Parked, StoppedAtSignal, GoingStraight, MovingSlowly, Turning };
std::string_view behaviour_name(Behaviour b);  // "parked", "stopped_at_signal", ...
std::optional<Behaviour> parse_behaviour(std::string_view s);

struct Actor {
  spd::ObjectClass type = spd::ObjectClass::Car;
  double l = 4.5, w = 1.8, h = 1.5;
  Path path;
  SpeedProfile speed;
  bool parked = false;  // never moves over the whole sequence
  // The actor exists in [t_begin, t_end] (seconds from the sequence start).
  double t_begin = -1e9, t_end = 1e9;
  int colour_seed = 0;
  std::string role;  // what the script does, for the manifest ("queue", "crossing", ...)
};

struct ActorState {
  Eigen::Vector2d p{0, 0};  // world xy of the box centre
  double yaw = 0;           // world yaw of the heading
  double speed = 0;
  Behaviour behaviour = Behaviour::Parked;
};

bool exists_at(const Actor& a, double t);
ActorState state_at(const Actor& a, double t);
// World z of the box centre (the ground is z = 0).
inline double centre_z(const Actor& a) { return a.h / 2; }

}  // namespace covlm::synth
