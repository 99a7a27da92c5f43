// The junction's signal over one sequence: one axis (arms 0 and 2, or arms 1 and 3) is green
// from the start, and at `switch_time` the other axis becomes green. A switch time beyond the
// sequence means the first axis stays green throughout.
#pragma once

namespace covlm::synth {

struct SignalPlan {
  int green_axis_at_start = 0;  // arm % 2 of the arms that start green
  double switch_time = 1e9;     // seconds from the sequence start

  bool green(int arm, double t) const {
    const bool first = (arm % 2) == green_axis_at_start;
    return t < switch_time ? first : !first;
  }
  // render_view's convention: < 0.5 is green for arms 1 and 3, >= 0.5 green for arms 0 and 2.
  double render_phase(double t) const { return green(0, t) ? 0.75 : 0.25; }
};

}  // namespace covlm::synth
