#include "builder/synth/timeline.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace covlm::synth {
namespace {
constexpr int64_t kPeriod = 100000;     // us
constexpr int64_t kPairWindow = 50000;  // us
int64_t jitter(Rng& rng, double ms) { return static_cast<int64_t>(std::llround(rng.uniform(-ms, ms) * 1000.0)); }
}  // namespace

std::string frame_id_string(int id) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%06d", id);
  return buf;
}

SequenceTimeline make_timeline(int64_t base, int n, int& vehicle_counter, int& infra_counter, Rng& rng) {
  SequenceTimeline tl;
  tl.base = base;
  for (int i = 0; i < n; ++i) {
    FrameTimes f;
    f.frame_id = frame_id_string(vehicle_counter++);
    f.pc_ts = base + kPeriod * i + (i == 0 ? 0 : jitter(rng, 3.0));
    f.img_ts = f.pc_ts + static_cast<int64_t>(std::llround(rng.uniform(60.0, 90.0) * 1000.0));
    tl.vehicle.push_back(f);
  }

  // The roadside's slots line up with the vehicle's, shifted by a per-sequence clock offset.
  const double scale = n / 180.0;
  const int lead = std::max(1, static_cast<int>(std::lround(rng.uniform(5.0, 15.0) * scale)));
  const int tail = std::max(0, static_cast<int>(std::lround(rng.uniform(3.0, 10.0) * scale)));
  const int drop_len = std::max(1, static_cast<int>(std::lround(rng.uniform(2.0, 7.0) * scale)));
  const int first = lead, last = std::max(first, n - 1 - tail);
  int drop_at = -1;
  if (last - first > 4 * drop_len + 10)
    drop_at = rng.uniform_int(first + (last - first) / 4, first + 3 * (last - first) / 4 - drop_len);
  const int64_t offset = static_cast<int64_t>(std::llround(rng.uniform(-40.0, 40.0) * 1000.0));
  std::vector<int> slot_of_infra;
  spd::FrameRange run;
  bool in_run = false;
  for (int j = first; j <= last; ++j) {
    const int id = infra_counter++;
    const bool dropped = drop_at >= 0 && j >= drop_at && j < drop_at + drop_len;
    if (dropped) {
      if (in_run) tl.infra_runs.push_back(run);
      in_run = false;
      continue;
    }
    FrameTimes f;
    f.frame_id = frame_id_string(id);
    f.pc_ts = base + offset + kPeriod * j + jitter(rng, 3.0);
    f.img_ts = f.pc_ts + static_cast<int64_t>(std::llround(rng.uniform(60.0, 90.0) * 1000.0));
    tl.infra.push_back(f);
    slot_of_infra.push_back(j);
    if (!in_run) run.start_frame_id = f.frame_id;
    run.end_frame_id = f.frame_id;
    in_run = true;
  }
  if (in_run) tl.infra_runs.push_back(run);

  // Nearest roadside frame in time, within the pairing window.
  tl.pair_of_vehicle.assign(static_cast<size_t>(n), -1);
  size_t k = 0;
  for (int i = 0; i < n; ++i) {
    const int64_t t = tl.vehicle[static_cast<size_t>(i)].pc_ts;
    while (k + 1 < tl.infra.size() && tl.infra[k + 1].pc_ts <= t) ++k;
    int best = -1;
    int64_t best_d = kPairWindow + 1;
    for (size_t c = (k == 0 ? 0 : k - 1); c < std::min(tl.infra.size(), k + 2); ++c) {
      const int64_t d = std::llabs(tl.infra[c].pc_ts - t);
      if (d < best_d) {
        best_d = d;
        best = static_cast<int>(c);
      }
    }
    if (best >= 0 && best_d <= kPairWindow) tl.pair_of_vehicle[static_cast<size_t>(i)] = best;
  }
  int64_t end = tl.vehicle.back().img_ts;
  if (!tl.infra.empty()) end = std::max(end, tl.infra.back().img_ts);
  tl.end = end;
  return tl;
}

}  // namespace covlm::synth
