// The generator's ground truth, written beside the SPD tree in ground-truth/ (never inside it)
// so tests of later stages can check the builder against what was scripted and what each side
// really saw. Format: docs/synthetic-data.md.
//   manifest.json  seed, options, generator version, noise parameters, counts, per-sequence facts
//   ego.jsonl      one row per vehicle frame
//   objects.jsonl  one row per cooperative label: (paired vehicle frame, actor some side saw)
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/spd/types.h"

namespace covlm::synth {

inline constexpr const char* kGeneratorVersion = "covlm-synth-1";

struct TruthEgo {
  std::string sequence_id, vehicle_frame;
  std::string infra_frame;   // the paired infrastructure frame; empty when unpaired
  int64_t timestamp = 0;     // vehicle point-cloud timestamp, us
  int64_t image_timestamp = 0;
  double x = 0, y = 0, yaw = 0;  // true vehicle LiDAR pose in the world (not the biased calib)
  double speed = 0;              // m/s
  std::string maneuver;          // the scripted segment's command, rules-v1 name
  char qa = 'A';                 // the segment's intended maneuver-QA letter
  int segment = 0;               // index into the sequence's segments
  bool clean = false;            // [t, t + 3 s] inside one segment and inside the sequence
  bool key_frame = false;        // select_key_frames over the sequence's paired frames
};

struct TruthObject {
  std::string vehicle_frame, sequence_id;
  std::string track_id;                    // cooperative track id
  std::string token;                       // cooperative label token; empty when unlabelled
  std::string veh_track_id, inf_track_id;  // the per-side ids this actor carries when seen
  spd::ObjectClass type = spd::ObjectClass::Car;
  bool visible_ego = false, visible_infra = false;
  bool labelled = false;                   // in cooperative/label; every row written is
  Eigen::Vector3d position{0, 0, 0};       // true centre, vehicle LiDAR frame at `timestamp`
  double yaw = 0;                          // true yaw in that frame
  double speed = 0;
  std::string role;                        // the actor's script: parked, queue, crossing, ...
  std::string behaviour;                   // scripted: parked, stopped_at_signal, ...
  bool behaviour_stable = false;           // the same behaviour over the whole +-1.5 s window
  // Within 1.5 s of an end of the cooperative track or of a gap in it: some paired frame in
  // [t - 1.5 s, t + 1.5 s] lacks the object's label, or the window leaves the paired frames.
  bool near_track_end = false;
  double track_max_displacement = 0;       // metres, over the labelled frames (true positions)
};

struct Truth {
  nlohmann::ordered_json manifest;  // kept as JSON: it mirrors the options and counts
  std::vector<TruthEgo> ego;
  std::vector<TruthObject> objects;
};

void write_truth(const Truth& truth, const std::filesystem::path& dir);
// Throws std::runtime_error naming the file and line on anything malformed.
Truth load_truth(const std::filesystem::path& dir);

nlohmann::ordered_json ego_to_json(const TruthEgo& e);
nlohmann::ordered_json object_to_json(const TruthObject& o);

}  // namespace covlm::synth
