#include "builder/synth/real_conventions.h"

#include <cmath>
#include <map>
#include <numbers>
#include <string>

#include "builder/util/rng.h"

namespace covlm::synth {
namespace {

constexpr double kPi = std::numbers::pi;

// The release's float noise at the image edge: xmax 1920.0000009999999.
constexpr double kEdgeNoise = 1e-6;

template <class L>
void push_edges(std::vector<L>& labels, int width, int height, RealConventionCounts& c) {
  for (auto& l : labels) {
    if (l.box2d.xmax >= width - 1e-9) {
      l.box2d.xmax = width + kEdgeNoise;
      ++c.edge_boxes;
    }
    if (l.box2d.ymax >= height - 1e-9) {
      l.box2d.ymax = height + kEdgeNoise;
      ++c.edge_boxes;
    }
  }
}

// A later copy of the first box with the same track id and a fresh token, as the raw release
// has them (the official tooling keeps the first).
void duplicate_first_track(std::vector<spd::Label>& labels, Rng& rng, RealConventionCounts& c) {
  for (const auto& l : labels) {
    if (l.track_id.empty() || l.track_id == "-1") continue;
    spd::Label copy = l;
    copy.token = rng.uuid();
    copy.center.x() += 0.3;
    labels.push_back(std::move(copy));
    ++c.duplicate_track_boxes;
    return;
  }
}

double flipped(double yaw) { return yaw > 0 ? yaw - kPi : yaw + kPi; }

}  // namespace

spd::WriteVariants apply_real_conventions(spd::Dataset& ds, const SynthOptions& o, RealConventionCounts* out) {
  RealConventionCounts c;
  Rng rng(seed_of({o.seed, 0x7265616cULL}));  // "real"

  // 1. The roadside combined projection (a general 3x3) with the matching cam_K.
  const Eigen::Matrix3d M = Eigen::Vector3d(kRealProjectionScaleX, kRealProjectionScaleY, 1.0).asDiagonal();
  const Eigen::Matrix3d M_inv = M.inverse();
  for (auto& f : ds.infra) {
    geom::Affine3& T = f.calib.virtuallidar_to_camera;
    T = geom::Affine3(M * T.A, M * T.t);
    f.calib.intrinsics.K = f.calib.intrinsics.K * M_inv;
    ++c.projections;
  }

  // 2. Side boxes: past the edge by float noise; alpha not normalised on the vehicle side
  //    (4.69 occurs) and always 0 on the roadside; a repeated track id every tenth frame.
  for (size_t i = 0; i < ds.vehicle.size(); ++i) {
    auto& f = ds.vehicle[i];
    push_edges(f.labels_lidar, o.width, o.height, c);
    push_edges(f.labels_camera, o.width, o.height, c);
    for (auto* labels : {&f.labels_lidar, &f.labels_camera})
      for (auto& l : *labels)
        if (l.alpha < 0) l.alpha += 2 * kPi;
    if (i % 10 == 5) duplicate_first_track(f.labels_lidar, rng, c);
  }
  for (size_t i = 0; i < ds.infra.size(); ++i) {
    auto& f = ds.infra[i];
    push_edges(f.labels_virtuallidar, o.width, o.height, c);
    push_edges(f.labels_camera, o.width, o.height, c);
    for (auto* labels : {&f.labels_virtuallidar, &f.labels_camera})
      for (auto& l : *labels) l.alpha = 0.0;
    if (i % 10 == 5) duplicate_first_track(f.labels_virtuallidar, rng, c);
  }

  // 3. Cooperative labels: an `inf` object's 2d_box is not an image box; now and then the
  //    cooperative type differs from the vehicle side's (Car there, Van here).
  for (auto& p : ds.coop)
    for (auto& l : p.labels) {
      if (l.from_side == spd::FromSide::Inf) {
        l.box2d = {rng.uniform(-30000.0, -20000.0), rng.uniform(-190000.0, -180000.0), rng.uniform(1000.0, 3000.0),
                   rng.uniform(5000.0, 6000.0)};
        ++c.coop_garbage_boxes;
      } else if (l.from_side == spd::FromSide::Coop && l.type == spd::ObjectClass::Car && rng.chance(0.05)) {
        l.type = spd::ObjectClass::Van;
        ++c.retyped_coop;
      }
    }

  // 4. Per sequence: the first pair's offset written as int 0; one vehicle frame a third of the
  //    way in left unpaired; one roadside-only track whose yaw flips by 180 deg on three
  //    consecutive frames (roadside boxes and the cooperative boxes taken from them).
  std::map<std::string, std::vector<size_t>> pairs_of;
  for (size_t k = 0; k < ds.coop.size(); ++k) pairs_of[ds.coop[k].vehicle_sequence].push_back(k);
  std::vector<char> drop(ds.coop.size(), 0);
  for (const auto& [seq, ks] : pairs_of) {
    ds.coop[ks.front()].system_error_offset = {0.0, 0.0};
    ++c.zero_offsets;
    if (ks.size() >= 6) drop[ks[ks.size() / 3]] = 1;

    std::map<std::string, std::vector<std::pair<size_t, size_t>>> inf_only;  // track -> (pair, label)
    for (size_t k : ks)
      for (size_t j = 0; j < ds.coop[k].labels.size(); ++j)
        if (ds.coop[k].labels[j].from_side == spd::FromSide::Inf) inf_only[ds.coop[k].labels[j].track_id].push_back({k, j});
    for (const auto& [track, seen] : inf_only) {
      if (seen.size() < 12) continue;
      for (size_t n = seen.size() / 2; n < seen.size() / 2 + 3; ++n) {
        spd::CoopLabel& l = ds.coop[seen[n].first].labels[seen[n].second];
        l.yaw = flipped(l.yaw);
        if (const auto it = ds.infra_index.find(ds.coop[seen[n].first].infrastructure_frame); it != ds.infra_index.end())
          for (auto& side : ds.infra[it->second].labels_virtuallidar)
            if (side.token == l.inf_token) side.yaw = flipped(side.yaw);
        ++c.yaw_flips;
      }
      break;
    }
  }

  // 5. Vehicle images 58 to 133 ms after their point clouds (the labels stay in point-cloud time).
  std::map<std::string, int> nth;
  for (auto& f : ds.vehicle) {
    const int n = nth[f.sequence_id]++;
    if (n == 0) f.image_timestamp = f.pointcloud_timestamp + 58000;
    if (n == 1) f.image_timestamp = f.pointcloud_timestamp + 133000;
  }

  std::vector<spd::CoopPair> kept;
  kept.reserve(ds.coop.size());
  for (size_t k = 0; k < ds.coop.size(); ++k) {
    if (drop[k]) {
      ++c.unpaired_vehicle_frames;
      continue;
    }
    kept.push_back(std::move(ds.coop[k]));
  }
  ds.coop = std::move(kept);
  ds.coop_index.clear();
  for (size_t k = 0; k < ds.coop.size(); ++k) ds.coop_index.emplace(ds.coop[k].vehicle_frame, k);

  if (out) *out = c;
  spd::WriteVariants v;
  v.dimensions_lwh = true;
  v.integral_zero_offset = true;
  v.infra_without_num_frames = true;
  v.infra_ros_width = o.width;
  v.infra_ros_height = o.height;
  return v;
}

}  // namespace covlm::synth
