// The scripted actors of one sequence: parked rows, traffic cones, vehicles queued at the red
// light that move off on green, through and turning traffic on green, late arrivals that stop
// at the new red, cyclists and motorcyclists, slow riders and walkers on the sidewalks,
// pedestrian groups on the crosswalks and a bus at its stop. Every class appears; no two actors
// (nor an actor and the ego) ever overlap.
#pragma once

#include <array>
#include <vector>

#include "builder/synth/actor.h"
#include "builder/synth/layout.h"
#include "builder/util/rng.h"
#include "builder/synth/signal.h"

namespace covlm::synth {

struct PopulationRequest {
  int count = 45;          // target number of actors (fewer if the scene runs out of room)
  double duration = 18.0;  // seconds
};

// Where the ego drives and the roadside looks, so actors go where a camera will see them.
struct EgoArms {
  int entry = 0, exit = 2;            // the arms the ego enters on and leaves along
  std::array<int, 2> roadside{2, 3};  // the two arms the roadside camera looks along
  double start_s = 60.0;              // the ego's distance from the centre at t = 0 (entry arm)
  double exit_reach = 0.0;            // its distance out along the exit arm at the end (0: not there)
  double v0 = 10.0;                   // its speed at t = 0
};

std::vector<Actor> make_population(const RoadLayout& layout, const Actor& ego, const EgoArms& arms,
                                   const SignalPlan& signal, const PopulationRequest& request,
                                   Rng& rng);

// Random dimensions (l, w, h) of a class, in metres.
void random_size(spd::ObjectClass c, Rng& rng, double& l, double& w, double& h);

}  // namespace covlm::synth
