// When each frame of a sequence was captured and how the two sides pair up. Vehicle frames run
// at 10 Hz (100 ms +- 3 ms) with the image 60-90 ms after the point cloud; the roadside runs on
// its own 10 Hz clock offset by up to +-40 ms, starts a little after and stops a little before
// the vehicle, and drops one short run of frames mid-sequence (its ids are skipped, as in the
// real data's gaps). A vehicle frame pairs with the nearest roadside frame within 50 ms, which
// leaves ~88 % of vehicle frames paired at 180 frames (the real release: 15371 of 17308).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "builder/spd/types.h"
#include "builder/util/rng.h"

namespace covlm::synth {

struct FrameTimes {
  std::string frame_id;
  int64_t pc_ts = 0, img_ts = 0;  // us
};

struct SequenceTimeline {
  int64_t base = 0;  // us; t = 0 of the sequence's scripts
  std::vector<FrameTimes> vehicle;
  std::vector<FrameTimes> infra;
  std::vector<int> pair_of_vehicle;  // index into `infra`, or -1
  std::vector<spd::FrameRange> infra_runs;  // contiguous runs of infra frame ids
  int64_t end = 0;  // us, after the last frame of either side

  double seconds(int64_t ts) const { return static_cast<double>(ts - base) * 1e-6; }
};

std::string frame_id_string(int id);  // 6 digits

// `vehicle_counter` and `infra_counter` hold the next free id on each side and are advanced.
SequenceTimeline make_timeline(int64_t base, int frames, int& vehicle_counter, int& infra_counter,
                               Rng& rng);

}  // namespace covlm::synth
