#include "builder/synth/truth_build.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

namespace covlm::synth {
using ojson = nlohmann::ordered_json;

namespace {

constexpr double kHorizon = 3.0;      // rules-v1 planning horizon, seconds
constexpr double kTrackWindow = 1.5;  // rules-v1 motion-state half window, seconds

bool clean_at(const SequenceScene& s, double t) {
  const Segment& seg = s.ego.segment_at(t);
  const double t_last = s.timeline.seconds(s.timeline.vehicle.back().pc_ts);
  return t >= seg.t0 && t + kHorizon <= seg.t1 && t + kHorizon <= t_last;
}

bool behaviour_stable(const Actor& a, double t) {
  const Behaviour b = state_at(a, t).behaviour;
  for (int k = -15; k <= 15; ++k) {
    const double tk = t + 0.1 * k;
    if (!exists_at(a, tk) || state_at(a, tk).behaviour != b) return false;
  }
  return true;
}

}  // namespace

void add_sequence_truth(const SequenceScene& s, const SequenceRecords& r, Truth& truth) {
  const auto& tl = s.timeline;
  const std::set<std::string> keys(s.key_frames.begin(), s.key_frames.end());
  for (size_t i = 0; i < tl.vehicle.size(); ++i) {
    const auto& f = tl.vehicle[i];
    const double t = tl.seconds(f.pc_ts);
    const ActorState st = state_at(s.ego_body, t);
    TruthEgo e;
    e.sequence_id = s.id;
    e.vehicle_frame = f.frame_id;
    const int j = tl.pair_of_vehicle[i];
    if (j >= 0) e.infra_frame = tl.infra[static_cast<size_t>(j)].frame_id;
    e.timestamp = f.pc_ts;
    e.image_timestamp = f.img_ts;
    e.x = st.p.x();
    e.y = st.p.y();
    e.yaw = st.yaw;
    e.speed = st.speed;
    const Segment& seg = s.ego.segment_at(t);
    e.maneuver = std::string(maneuver_name(seg.maneuver));
    e.qa = seg.qa;
    e.segment = s.ego.segment_index(t);
    e.clean = clean_at(s, t);
    e.key_frame = keys.count(f.frame_id) > 0;
    truth.ego.push_back(std::move(e));
  }

  // Per actor: over the paired frames, whether it is labelled, for the track-end flag, and the
  // largest displacement from its first labelled position.
  std::vector<size_t> paired;
  for (size_t i = 0; i < tl.vehicle.size(); ++i)
    if (tl.pair_of_vehicle[i] >= 0) paired.push_back(i);
  std::vector<double> max_disp(s.actors.size(), 0.0);
  for (size_t a = 0; a < s.actors.size(); ++a) {
    bool have_first = false;
    Eigen::Vector2d first_pos = Eigen::Vector2d::Zero();
    for (size_t i : paired) {
      if (r.coop_token[i][a].empty()) continue;
      const Eigen::Vector2d p = state_at(s.actors[a].actor, tl.seconds(tl.vehicle[i].pc_ts)).p;
      if (!have_first) first_pos = p;
      have_first = true;
      max_disp[a] = std::max(max_disp[a], (p - first_pos).norm());
    }
  }
  // Near an end of the cooperative track, or of a gap in it: some paired frame within 1.5 s is
  // missing the object, or the window runs past the sequence's paired frames.
  const auto near_track_end = [&](size_t a, size_t k) {
    const double t = tl.seconds(tl.vehicle[paired[k]].pc_ts);
    if (t - kTrackWindow < tl.seconds(tl.vehicle[paired.front()].pc_ts) ||
        t + kTrackWindow > tl.seconds(tl.vehicle[paired.back()].pc_ts))
      return true;
    // Frames are 0.1 s apart, so the window spans at most ~31 paired frames either side.
    for (size_t m = k > 40 ? k - 40 : 0; m < std::min(paired.size(), k + 41); ++m) {
      const double tm = tl.seconds(tl.vehicle[paired[m]].pc_ts);
      if (std::abs(tm - t) <= kTrackWindow && r.coop_token[paired[m]][a].empty()) return true;
    }
    return false;
  };
  for (size_t k = 0; k < paired.size(); ++k) {
    const size_t i = paired[k];
    const int j = tl.pair_of_vehicle[i];
    const auto& f = tl.vehicle[i];
    const double t = tl.seconds(f.pc_ts);
    const geom::Rigid3 w2l = s.ego_lidar_to_world(t).inverse();
    for (size_t a = 0; a < s.actors.size(); ++a) {
      const Actor& act = s.actors[a].actor;
      // Rows for labelled objects only: an actor no side sees has nothing to check against.
      if (!exists_at(act, t) || r.coop_token[i][a].empty()) continue;
      const ActorState st = state_at(act, t);
      const SensorBox b = sensor_box(w2l, act, st);
      TruthObject o;
      o.vehicle_frame = f.frame_id;
      o.sequence_id = s.id;
      o.track_id = s.actors[a].coop_track;
      o.token = r.coop_token[i][a];
      o.veh_track_id = s.actors[a].veh_track;
      o.inf_track_id = s.actors[a].inf_track;
      o.type = act.type;
      o.visible_ego = r.veh_seen[i][a] != 0;
      o.visible_infra = r.inf_seen[static_cast<size_t>(j)][a] != 0;
      o.labelled = !o.token.empty();
      o.position = b.center;
      o.yaw = b.yaw;
      o.speed = st.speed;
      o.role = act.role;
      o.behaviour = std::string(behaviour_name(st.behaviour));
      o.behaviour_stable = behaviour_stable(act, t);
      o.near_track_end = near_track_end(a, k);
      o.track_max_displacement = max_disp[a];
      truth.objects.push_back(std::move(o));
    }
  }
}

ojson sequence_manifest(const SequenceScene& s, const SequenceRecords& r) {
  ojson j = ojson::object();
  j["sequence_id"] = s.id;
  j["index"] = s.index;
  j["split"] = s.split;
  j["location"] = s.location->layout.name;
  j["ego_script"] = std::string(ego_script_name(s.ego.kind));
  j["ego_entry_arm"] = s.ego.arm;
  j["vehicle_frames"] = {{"first", s.timeline.vehicle.front().frame_id},
                         {"last", s.timeline.vehicle.back().frame_id},
                         {"count", s.timeline.vehicle.size()}};
  j["infra_frames"] = {{"first", s.timeline.infra.empty() ? "" : s.timeline.infra.front().frame_id},
                       {"last", s.timeline.infra.empty() ? "" : s.timeline.infra.back().frame_id},
                       {"count", s.timeline.infra.size()}};
  j["pairs"] = r.coop.size();
  j["key_frames"] = s.key_frames;
  j["time_range_us"] = {s.timeline.base, s.timeline.end};
  j["signal"] = {{"green_arms_at_start", s.ego.signal.green_axis_at_start == 0 ? "0,2" : "1,3"},
                 {"switch_time_s", s.ego.signal.switch_time}};
  j["calibration_bias"] = {{"dx_m", s.bias_dx}, {"dy_m", s.bias_dy}, {"dyaw_rad", s.bias_yaw},
                           {"about", "intersection centre"}};
  ojson segs = ojson::array();
  for (const auto& seg : s.ego.segments)
    segs.push_back({{"start_s", seg.t0}, {"end_s", std::min(seg.t1, 1e6)},
                    {"maneuver", std::string(maneuver_name(seg.maneuver))}, {"qa", std::string(1, seg.qa)}});
  j["segments"] = segs;
  std::map<std::string, int> roles, classes;
  for (const auto& a : s.actors) {
    roles[a.actor.role]++;
    classes[std::string(spd::class_name(a.actor.type))]++;
  }
  j["actors"] = s.actors.size();
  j["actor_roles"] = roles;
  j["actor_classes"] = classes;
  j["ego_inf_track_id"] = s.ego_inf_track;
  if (s.single_frame_actor >= 0)
    j["single_frame_actor"] = {{"track_id", s.actors[static_cast<size_t>(s.single_frame_actor)].coop_track},
                               {"vehicle_frame", s.single_frame_vehicle_frame}};
  return j;
}

}  // namespace covlm::synth
