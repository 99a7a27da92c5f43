// One sequence's scripted world: where and when, the ego's plan, the actors with their track
// ids, the rigs, and the calibration bias the written ego poses carry.
#pragma once

#include <string>
#include <vector>

#include "builder/geometry/rigid.h"
#include "builder/synth/actor.h"
#include "builder/synth/ego_script.h"
#include "builder/synth/locations.h"
#include "builder/synth/options.h"
#include "builder/util/rng.h"
#include "builder/synth/rigs.h"
#include "builder/synth/timeline.h"

namespace covlm::synth {

struct SceneActor {
  Actor actor;
  std::string coop_track, veh_track, inf_track;  // 6 digits, distinct number ranges
};

struct SequenceScene {
  int index = 0;  // generation order (0-based), seeds the sequence's random streams
  std::string id, split;
  const Location* location = nullptr;
  VehicleRig vehicle_rig;
  RoadsideRig roadside_rig;
  EgoPlan ego;
  Actor ego_body;               // the ego as a scene object (the roadside sees it)
  std::string ego_inf_track;    // its roadside track id
  std::vector<SceneActor> actors;
  SequenceTimeline timeline;
  std::vector<std::string> key_frames;  // vehicle frame ids
  // Written novatel_to_world = bias * true novatel_to_world (a world-frame rigid error about
  // the intersection centre); system_error_offset undoes it at that centre.
  geom::Rigid3 bias;
  double bias_dx = 0, bias_dy = 0, bias_yaw = 0;
  int single_frame_actor = -1;  // index into actors, or -1
  std::string single_frame_vehicle_frame;

  // True vehicle LiDAR -> world at time t (seconds from the sequence start).
  geom::Rigid3 ego_lidar_to_world(double t) const;
};

// What runs on across sequences: the frame-id and track-id counters and the next start time.
struct SceneCounters {
  int vehicle_frame = 0, infra_frame = 0;
  int coop_track = 1000, veh_track = 9000, inf_track = 30000;
  int64_t next_start = 1626155122981522;  // us: the real sample's first frame
};

// The k-th sequence (generation order) of a tree: timeline, ego plan, actors, ids, bias.
// `global` is the tree-wide stream (gaps between sequences, track-id skips).
SequenceScene make_scene(const SynthOptions& options, int k, const std::string& id,
                         const std::string& split, SceneCounters& counters, Rng& global);

}  // namespace covlm::synth
