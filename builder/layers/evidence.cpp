#include "builder/layers/evidence.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <numbers>
#include <tuple>

#include "builder/layers/categories.h"
#include "builder/layers/motion_map.h"
#include "builder/layers/yaw_flip.h"
#include "builder/spd/transforms.h"

namespace covlm {
namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

bool valid_track_id(const std::string& id) { return !id.empty() && id != "-1"; }

// Greedy one-to-one assignment of side labels to cooperative boxes by ascending distance.
void assign_side(const std::vector<Eigen::Vector2d>& coop, const std::vector<Eigen::Vector2d>& side,
                 double radius, std::vector<int>& match, std::vector<double>& dist) {
  std::vector<std::tuple<double, int, int>> cand;
  for (int i = 0; i < static_cast<int>(coop.size()); ++i)
    for (int j = 0; j < static_cast<int>(side.size()); ++j) {
      const double d = (coop[static_cast<size_t>(i)] - side[static_cast<size_t>(j)]).norm();
      if (d <= radius) cand.emplace_back(d, i, j);
    }
  std::sort(cand.begin(), cand.end());
  std::vector<char> used(side.size(), 0);
  match.assign(coop.size(), -1);
  dist.assign(coop.size(), -1);
  for (const auto& [d, i, j] : cand) {
    if (match[static_cast<size_t>(i)] >= 0 || used[static_cast<size_t>(j)]) continue;
    match[static_cast<size_t>(i)] = j;
    dist[static_cast<size_t>(i)] = d;
    used[static_cast<size_t>(j)] = 1;
  }
}

// The observation nearest to t within tol, if any.
const TrackObservation* nearest_observation(const Track& track, int64_t t_us, int64_t tol_us) {
  auto it = std::lower_bound(track.begin(), track.end(), t_us,
                             [](const TrackObservation& o, int64_t t) { return o.t_us < t; });
  const TrackObservation* best = nullptr;
  int64_t best_dt = tol_us + 1;
  for (auto c : {it, it == track.begin() ? track.end() : it - 1}) {
    if (c == track.end()) continue;
    const int64_t dt = std::llabs(c->t_us - t_us);
    if (dt < best_dt) {
      best_dt = dt;
      best = &*c;
    }
  }
  return best;
}

// Slow enough to be stopped; from rules-v3 also any window that moves no further than label
// jitter, whatever its length.
bool stationary_in_window(const MotionResult& m, const MotionRules& r) {
  return m.smoothed_speed_mps < r.stopped_max_speed_mps ||
         (r.stopped_max_window_displacement_m > 0 &&
          m.smoothed_speed_mps * m.window_extent_s <= r.stopped_max_window_displacement_m);
}

}  // namespace

SequenceTracks build_tracks(const spd::Dataset& ds, const std::vector<const spd::CoopPair*>& pairs) {
  SequenceTracks out;
  for (const spd::CoopPair* p : pairs) {
    const spd::VehicleFrame* vf = ds.find_vehicle(p->vehicle_frame);
    if (!vf) continue;
    const geom::Rigid3 to_world = spd::vehicle_lidar_to_world(vf->calib);
    const double ego_yaw = geom::yaw_of(to_world.R);
    for (const auto& l : p->labels) {
      if (!valid_track_id(l.track_id)) continue;
      const Eigen::Vector3d w = to_world * l.center;
      out.by_track[l.track_id].push_back(
          {vf->pointcloud_timestamp, w.head<2>(), geom::wrap_angle(l.yaw + ego_yaw)});
    }
  }
  for (auto& [id, track] : out.by_track)
    std::sort(track.begin(), track.end(),
              [](const TrackObservation& a, const TrackObservation& b) { return a.t_us < b.t_us; });
  return out;
}

EgoTrack build_ego_track(const std::vector<const spd::VehicleFrame*>& frames) {
  EgoTrack track;
  for (const spd::VehicleFrame* f : frames)
    track.push_back({f->pointcloud_timestamp, spd::vehicle_lidar_to_world(f->calib)});
  std::sort(track.begin(), track.end(), [](const EgoPose& a, const EgoPose& b) { return a.t_us < b.t_us; });
  // Duplicate timestamps would make interpolation divide by zero; keep the first.
  track.erase(std::unique(track.begin(), track.end(),
                          [](const EgoPose& a, const EgoPose& b) { return a.t_us == b.t_us; }),
              track.end());
  return track;
}

std::vector<SourceMatch> match_source_views(const std::vector<Eigen::Vector2d>& coop_xy,
                                            const std::vector<Eigen::Vector2d>& ego_xy,
                                            const std::vector<Eigen::Vector2d>& infra_xy,
                                            double radius_m) {
  std::vector<int> em, im;
  std::vector<double> ed, id;
  assign_side(coop_xy, ego_xy, radius_m, em, ed);
  assign_side(coop_xy, infra_xy, radius_m, im, id);
  std::vector<SourceMatch> out(coop_xy.size());
  for (size_t i = 0; i < coop_xy.size(); ++i) {
    auto& m = out[i];
    m.ego_label = em[i];
    m.infra_label = im[i];
    m.ego_m = ed[i];
    m.infra_m = id[i];
    const bool e = em[i] >= 0, r = im[i] >= 0;
    m.view = e && r ? SourceView::Both : e ? SourceView::EgoOnly : r ? SourceView::InfraOnly
                                                                     : SourceView::Unmatched;
  }
  return out;
}

MotionResult classify_motion(const Track& track, int64_t t0_us, const MotionRules& r) {
  MotionResult out;
  const int64_t half = static_cast<int64_t>(std::llround(r.window_half_s * 1e6));
  auto lo = std::lower_bound(track.begin(), track.end(), t0_us - half,
                             [](const TrackObservation& o, int64_t t) { return o.t_us < t; });
  auto hi = std::upper_bound(track.begin(), track.end(), t0_us + half,
                             [](int64_t t, const TrackObservation& o) { return t < o.t_us; });
  out.frames_in_window = static_cast<int>(hi - lo);
  if (out.frames_in_window < r.min_observations) return out;  // unknown
  const TrackObservation& first = *lo;
  const TrackObservation& last = *(hi - 1);
  out.window_extent_s = static_cast<double>(last.t_us - first.t_us) * 1e-6;
  // Displacement over time, not path length: label jitter would otherwise read as speed.
  out.smoothed_speed_mps = out.window_extent_s > 0 ? (last.pos - first.pos).norm() / out.window_extent_s : 0.0;
  // A 180 deg flip of the box's yaw on a straight path is not a turn (yaw_flip.h).
  out.yaw_change_deg = yaw_change_without_flips({&*lo, static_cast<size_t>(hi - lo)}).deg;
  if (stationary_in_window(out, r)) {
    double max_move = 0;
    for (const auto& o : track) max_move = std::max(max_move, (o.pos - track.front().pos).norm());
    out.state = max_move <= r.parked_max_track_displacement_m ? MotionState::Parked
                                                               : MotionState::StoppedAtSignal;
  } else if (std::abs(out.yaw_change_deg) >= r.turning_min_yaw_change_deg) {
    out.state = MotionState::Turning;
  } else if (out.smoothed_speed_mps < r.moving_slowly_max_speed_mps) {
    out.state = MotionState::MovingSlowly;
  } else {
    out.state = MotionState::GoingStraight;
  }
  return out;
}

double instant_speed(const Track& track, int64_t t0_us) {
  if (track.size() < 2) return 0.0;
  auto it = std::lower_bound(track.begin(), track.end(), t0_us,
                             [](const TrackObservation& o, int64_t t) { return o.t_us < t; });
  if (it == track.end()) it = track.end() - 1;
  auto a = it == track.begin() ? it : it - 1;
  auto b = (it + 1 == track.end() || it->t_us != t0_us) ? it : it + 1;
  if (a == b) b = a + 1 == track.end() ? a : a + 1;
  if (a == b) return 0.0;
  const double dt = static_cast<double>(b->t_us - a->t_us) * 1e-6;
  return dt > 0 ? (b->pos - a->pos).norm() / dt : 0.0;
}

std::string position_bin(double x_lateral, double y_forward, const EvidenceRules& r) {
  std::string fr = y_forward > r.front_rear_min_forward_m ? "front"
                   : y_forward < -r.front_rear_min_forward_m ? "rear" : "";
  std::string lr = x_lateral > r.left_right_min_lateral_m ? "right"
                   : x_lateral < -r.left_right_min_lateral_m ? "left" : "";
  if (fr.empty() && lr.empty()) return "overlap";
  if (fr.empty()) return lr;
  if (lr.empty()) return fr;
  return fr + "_" + lr;
}

RelativeHeading relative_heading(double object_world_yaw, double ego_world_yaw, const EvidenceRules& r) {
  const double d = std::abs(geom::wrap_angle(object_world_yaw - ego_world_yaw)) * kRadToDeg;
  if (d < r.heading_same_max_deg) return RelativeHeading::Same;
  if (d > r.heading_opposite_min_deg) return RelativeHeading::Opposite;
  return RelativeHeading::Crossing;
}

std::vector<ObjectRecord> build_frame_evidence(const spd::Dataset& ds, const spd::CoopPair& pair,
                                               const SequenceTracks& tracks, const EgoTrack& ego,
                                               const Rules& rules, const spd::LaneIndex* lanes) {
  std::vector<ObjectRecord> out;
  const spd::VehicleFrame* vf = ds.find_vehicle(pair.vehicle_frame);
  if (!vf) return out;
  const spd::InfraFrame* inf = ds.find_infra(pair.infrastructure_frame);
  const geom::Rigid3 veh_to_world = spd::vehicle_lidar_to_world(vf->calib);
  const double ego_yaw = geom::yaw_of(veh_to_world.R);
  const int64_t t0 = vf->pointcloud_timestamp;

  std::vector<Eigen::Vector2d> coop_xy, ego_xy, infra_xy;
  for (const auto& l : pair.labels) coop_xy.push_back(l.center.head<2>());
  for (const auto& l : vf->labels_lidar) ego_xy.push_back(l.center.head<2>());
  // Where the map rule places boxes: through the roadside's calibration, which the pair's
  // system_error_offset corrects the vehicle's localisation error against (a metre or so, as
  // far as a parked row stands from its lane); the vehicle's own without a roadside frame.
  geom::Rigid3 box_to_map = veh_to_world;
  if (inf) {
    const geom::Rigid3 i2v = spd::infra_lidar_to_vehicle_lidar(inf->calib, vf->calib, pair.system_error_offset);
    for (const auto& l : inf->labels_virtuallidar) infra_xy.push_back((i2v * l.center).head<2>());
    box_to_map = spd::infra_lidar_to_world(inf->calib) * i2v.inverse();
  }
  const auto matches = match_source_views(coop_xy, ego_xy, infra_xy, rules.evidence.match_radius_m);

  const int64_t future = t0 + static_cast<int64_t>(std::llround(rules.cdqa.future_s * 1e6));
  const int64_t tol = static_cast<int64_t>(std::llround(rules.cdqa.future_tolerance_s * 1e6));
  static const Track kNoTrack;
  for (size_t i = 0; i < pair.labels.size(); ++i) {
    const spd::CoopLabel& l = pair.labels[i];
    const SourceMatch& m = matches[i];
    ObjectRecord o;
    o.object_index = static_cast<int>(i);
    o.coop_token = l.token;
    o.track_id = l.track_id;
    o.category_raw = std::string(spd::class_name(l.type));
    o.category = std::string(category_name(public_category(l.type)));
    o.from_side = std::string(spd::from_side_name(l.from_side));
    o.source = m.view;
    o.ego_match_m = m.ego_m;
    o.infra_match_m = m.infra_m;
    if (m.ego_label >= 0) o.ego_label_token = vf->labels_lidar[static_cast<size_t>(m.ego_label)].token;
    if (m.infra_label >= 0) o.infra_label_token = inf->labels_virtuallidar[static_cast<size_t>(m.infra_label)].token;
    o.local_x = l.center.x();
    o.local_y = l.center.y();
    const Eigen::Vector2d lf = to_lateral_forward(l.center);
    o.x_lateral = lf.x();
    o.y_forward = lf.y();
    o.distance_m = lf.norm();
    o.bearing_deg = std::atan2(o.x_lateral, o.y_forward) * kRadToDeg;
    o.position_bin = position_bin(o.x_lateral, o.y_forward, rules.evidence);
    o.yaw_rad = l.yaw;
    o.heading = relative_heading(l.yaw + ego_yaw, ego_yaw, rules.evidence);

    auto it = valid_track_id(l.track_id) ? tracks.by_track.find(l.track_id) : tracks.by_track.end();
    const Track& track = it == tracks.by_track.end() ? kNoTrack : it->second;
    o.speed_mps = instant_speed(track, t0);
    const MotionResult mr = classify_motion(track, t0, rules.evidence.motion);
    o.motion = lanes ? apply_map_rule(mr.state, l.type, (box_to_map * l.center).head<2>(), *lanes,
                                      rules.evidence.motion)
                     : mr.state;
    o.smoothed_speed_mps = mr.smoothed_speed_mps;
    o.yaw_change_deg = mr.yaw_change_deg;
    o.track_frames_in_window = mr.frames_in_window;
    o.window_extent_sec = mr.window_extent_s;
    if (const TrackObservation* fo = nearest_observation(track, future, tol)) {
      if (auto ep = ego_position_at(ego, fo->t_us)) o.future_distance_m = (fo->pos - ep->head<2>()).norm();
      if (const TrackObservation* now = nearest_observation(track, t0, tol)) {
        const Eigen::Vector2d heading(std::cos(now->yaw), std::sin(now->yaw)), moved = fo->pos - now->pos;
        o.future_speed_mps = instant_speed(track, fo->t_us);
        o.future_heading_change_deg = std::abs(geom::wrap_angle(fo->yaw - now->yaw)) * kRadToDeg;
        o.future_lateral_m = std::abs(heading.x() * moved.y() - heading.y() * moved.x());
      }
    }
    out.push_back(std::move(o));
  }
  return out;
}

}  // namespace covlm
