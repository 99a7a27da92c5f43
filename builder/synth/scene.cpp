#include "builder/synth/scene.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "builder/keyframes.h"
#include "builder/synth/population.h"
#include "builder/synth/routes.h"
#include "builder/synth/sequence_records.h"
#include "builder/synth/visibility.h"

namespace covlm::synth {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Random streams per sequence: seed_of({seed, sequence index, stream}); 2 and 3 are the label
// noise and token streams (sequence_records.cpp), 5 and 7 the point clouds (media_jobs.cpp).
enum Stream : uint64_t { kScene = 1, kTime = 4, kBias = 6 };

std::string track_string(int v) { return frame_id_string(v); }

int next_track(int& counter, Rng& rng) {
  const int id = counter;
  counter += 1 + (rng.chance(0.15) ? rng.uniform_int(1, 3) : 0);
  return id;
}

// The world-frame error of the written ego poses: a translation of 0.5-1.5 m in a random
// direction and (with noise) a yaw of 0.05-0.15 degrees, both about the intersection centre.
void make_bias(SequenceScene& s, bool noisy, Rng& rng) {
  const double mag = rng.uniform(0.5, 1.5);
  const double dir = rng.uniform(-std::numbers::pi, std::numbers::pi);
  const double yaw = rng.sign() * rng.uniform(0.05, 0.15) * kDeg;
  s.bias_dx = mag * std::cos(dir);
  s.bias_dy = mag * std::sin(dir);
  s.bias_yaw = noisy ? yaw : 0.0;
  const Eigen::Vector3d c(s.location->layout.center.x(), s.location->layout.center.y(), 0.0);
  s.bias.R = geom::rot_z(s.bias_yaw);
  s.bias.t = c + Eigen::Vector3d(s.bias_dx, s.bias_dy, 0.0) - s.bias.R * c;
}

EgoScriptKind script_for(const SynthOptions& o, int k) {
  if (o.ego_script != EgoScriptKind::Auto) return o.ego_script;
  static constexpr EgoScriptKind kCycle[] = {EgoScriptKind::LaneChange, EgoScriptKind::StopAndGo,
                                             EgoScriptKind::LeftTurn, EgoScriptKind::RightTurn};
  return kCycle[k % 4];
}

// A pedestrian stepping out just ahead of the ego around one key frame and gone right after:
// it exists from just before that frame's point cloud to just after its image. Candidate spots
// are tried until one is clear of every actor and visible to the ego camera.
bool single_frame_pedestrian(SequenceScene& s, const FrameTimes& f, Rng& rng) {
  const double t_pc = s.timeline.seconds(f.pc_ts), t_img = s.timeline.seconds(f.img_ts);
  const ActorState ego = state_at(s.ego_body, t_pc);
  const Eigen::Vector2d fwd(std::cos(ego.yaw), std::sin(ego.yaw));
  const Eigen::Vector2d left(-fwd.y(), fwd.x());
  Actor a;
  a.type = spd::ObjectClass::Pedestrian;
  random_size(a.type, rng, a.l, a.w, a.h);
  a.colour_seed = rng.uniform_int(0, 1 << 30);
  a.role = "single_frame";
  a.t_begin = t_pc - 0.005;
  a.t_end = t_img + 0.005;
  const double v = 1.2;
  a.speed.v0 = v;
  a.speed.s0 = 1.0 - v * t_pc;  // 1 m along its path at the point-cloud time
  const geom::Rigid3 l2w_img = s.ego_lidar_to_world(t_img);
  const Camera cam = make_camera(s.vehicle_rig.intrinsics, s.vehicle_rig.lidar_to_camera * l2w_img.inverse(),
                                 s.vehicle_rig.width, s.vehicle_rig.height);
  ViewParams params;
  params.range = kEgoRange;
  params.sensor_xy = l2w_img.t.head<2>();
  for (const double ahead : {9.0, 12.0, 7.0, 15.0, 20.0})
    for (const double side : {0.0, 1.2, -1.2, 2.4, -2.4}) {
      const Eigen::Vector2d at = ego.p + ahead * fwd + side * left;
      a.path = straight_path(at - 1.0 * left, at + 4.0 * left);
      std::vector<WorldBox> boxes;
      bool clear = true;
      for (const auto& sa : s.actors) {
        const Actor& o = sa.actor;
        if (!exists_at(o, t_img)) continue;
        const ActorState st = state_at(o, t_img);
        if ((st.p - state_at(a, t_img).p).norm() < 0.5 * (o.l + a.l) + 0.5) clear = false;
        boxes.push_back({{st.p.x(), st.p.y(), centre_z(o)}, o.l, o.w, o.h, st.yaw, true});
      }
      if (!clear) continue;
      const ActorState st = state_at(a, t_img);
      boxes.push_back({{st.p.x(), st.p.y(), centre_z(a)}, a.l, a.w, a.h, st.yaw, true});
      if (!compute_visibility(boxes, cam, params).back().visible) continue;
      s.actors.push_back({std::move(a), "", "", ""});
      s.single_frame_actor = static_cast<int>(s.actors.size()) - 1;
      s.single_frame_vehicle_frame = f.frame_id;
      return true;
    }
  return false;
}

}  // namespace

geom::Rigid3 SequenceScene::ego_lidar_to_world(double t) const {
  const ActorState st = state_at(ego_body, t);
  return lidar_to_world(st.p, st.yaw);
}

SequenceScene make_scene(const SynthOptions& o, int k, const std::string& id, const std::string& split,
                         SceneCounters& counters, Rng& global) {
  SequenceScene s;
  s.index = k;
  s.id = id;
  s.split = split;
  s.location = &location_for_sequence(k);
  s.vehicle_rig = vehicle_rig(o.width, o.height);
  s.roadside_rig = roadside_rig(*s.location, o.width, o.height);
  const int frames = frames_of(o, k);
  const double duration = frames * 0.1;

  Rng time_rng(seed_of({o.seed, static_cast<uint64_t>(k), kTime}));
  s.timeline = make_timeline(counters.next_start, frames, counters.vehicle_frame, counters.infra_frame, time_rng);
  // Each sequence on its own time range, with a gap of a minute to ten after the previous one.
  counters.next_start = s.timeline.end + static_cast<int64_t>(std::llround(global.uniform(60.0, 600.0) * 1e6));
  std::vector<std::string> paired;
  for (size_t i = 0; i < s.timeline.vehicle.size(); ++i)
    if (s.timeline.pair_of_vehicle[i] >= 0) paired.push_back(s.timeline.vehicle[i].frame_id);
  s.key_frames = select_key_frames(paired);

  Rng rng(seed_of({o.seed, static_cast<uint64_t>(k), kScene}));
  // The ego enters on one of the two arms beside the roadside pole, so it drives towards the area
  // the roadside camera watches and both views overlap around the junction.
  const int corner = s.location->mount.corner;
  s.ego = make_ego_plan(script_for(o, k), o.ego_speed, s.location->layout,
                        {corner % 4, (corner + 1) % 4}, rng, duration);
  s.ego_body.type = spd::ObjectClass::Car;
  s.ego_body.l = s.ego.l;
  s.ego_body.w = s.ego.w;
  s.ego_body.h = s.ego.h;
  s.ego_body.path = s.ego.path;
  s.ego_body.speed = s.ego.speed;
  s.ego_body.colour_seed = 7;
  s.ego_body.role = "ego";

  PopulationRequest req;
  // Busier scenes are more common (density 2u on [min, max], mean two thirds of the way up).
  req.count = o.actors_min + static_cast<int>(std::floor(std::sqrt(rng.uniform()) * (o.actors_max - o.actors_min + 1)));
  req.count = std::min(req.count, o.actors_max);
  req.duration = duration;
  EgoArms arms;
  arms.entry = s.ego.arm;
  arms.exit = exit_arm(s.ego.arm, s.ego.kind == EgoScriptKind::LeftTurn    ? Turn::Left
                                  : s.ego.kind == EgoScriptKind::RightTurn ? Turn::Right
                                                                           : Turn::Straight);
  arms.roadside = {(corner + 2) % 4, (corner + 3) % 4};
  arms.start_s = (s.ego.path.at(0.0).p - s.location->layout.center).norm();
  arms.v0 = s.ego.speed.v0;
  {
    // How far out along the exit arm the ego gets by the end (0 while still before the centre).
    const Eigen::Vector2d end = state_at(s.ego_body, duration).p - s.location->layout.center;
    const double along = end.dot(arm_direction(s.location->layout, arms.exit));
    arms.exit_reach = std::max(0.0, along);
  }
  for (auto& a : make_population(s.location->layout, s.ego_body, arms, s.ego.signal, req, rng))
    s.actors.push_back({std::move(a), "", "", ""});
  if (o.single_frame_actor && !s.key_frames.empty()) {
    const std::string& f = s.key_frames[s.key_frames.size() / 2];
    for (const auto& vf : s.timeline.vehicle)
      if (vf.frame_id == f) single_frame_pedestrian(s, vf, rng);
  }
  // Three separate id spaces, so a cooperative track id never equals a per-side one.
  for (auto& a : s.actors) {
    a.coop_track = track_string(next_track(counters.coop_track, global));
    a.veh_track = track_string(next_track(counters.veh_track, global));
    a.inf_track = track_string(next_track(counters.inf_track, global));
  }
  s.ego_inf_track = track_string(next_track(counters.inf_track, global));

  Rng bias_rng(seed_of({o.seed, static_cast<uint64_t>(k), kBias}));
  make_bias(s, o.noise == NoiseMode::Default, bias_rng);
  return s;
}

}  // namespace covlm::synth
