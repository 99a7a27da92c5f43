// The SPD records of one sequence: per vehicle and roadside frame what its camera sees
// (visibility.h), the labels of what it sees (at the point-cloud and at the image timestamp,
// with annotation noise), the calibration as written (ego poses with the sequence's bias), and
// per paired frame the cooperative labels: the union of both sides in the vehicle LiDAR frame.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "builder/spd/types.h"
#include "builder/synth/labels.h"
#include "builder/synth/scene.h"

namespace covlm::synth {

inline constexpr double kEgoRange = 100.0;    // metres
inline constexpr double kInfraRange = 110.0;  // metres

struct SequenceRecords {
  std::vector<spd::VehicleFrame> vehicle;
  std::vector<spd::InfraFrame> infra;
  std::vector<spd::CoopPair> coop;  // one per paired vehicle frame, in vehicle frame order
  // [vehicle frame][actor] / [infra frame][actor]: labelled on that side (the ego body, which
  // only the roadside labels, is not an actor).
  std::vector<std::vector<char>> veh_seen, inf_seen;
  // [vehicle frame][actor]: the cooperative label's token, empty when not labelled.
  std::vector<std::vector<std::string>> coop_token;
};

// Deterministic in (scene, noise, seed). `seed` feeds the noise and token streams.
SequenceRecords make_sequence_records(const SequenceScene& scene, const LabelNoise& noise,
                                      uint64_t seed);

// The planar error the written calibration leaves at `q_world` in a frame, and the offset that
// the cooperative record carries (the error at the intersection centre, negated).
spd::SystemErrorOffset system_error_offset(const SequenceScene& scene, double t);

// The true box of an actor state in a sensor frame given world -> sensor.
SensorBox sensor_box(const geom::Rigid3& world_to_sensor, const Actor& a, const ActorState& st);

}  // namespace covlm::synth
