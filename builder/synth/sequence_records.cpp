#include "builder/synth/sequence_records.h"

#include "builder/synth/visibility.h"

namespace covlm::synth {
namespace {


std::string side_path(const char* folder, const std::string& id, const char* ext) {
  return std::string(folder) + "/" + id + ext;
}

struct SideLabels {
  std::vector<spd::Label> at_pc, at_img;
  std::vector<char> seen;
  std::vector<std::string> token;  // of the point-cloud-time label, per object
  std::vector<ObjectView> views;
};

// Labels one camera's view. `objects` are the actors (then the ego body when the roadside
// looks). world_to_sensor_* map the world into the (virtual) LiDAR frame at each timestamp.
SideLabels label_view(const std::vector<const Actor*>& objects,
                      const std::vector<const std::string*>& tracks, const Camera& cam,
                      const ViewParams& params, const spd::Intrinsics& k,
                      const geom::Rigid3& lidar_to_camera, const geom::Rigid3& w2s_pc,
                      const geom::Rigid3& w2s_img, double t_pc, double t_img,
                      const LabelNoise& noise, Rng& noise_rng, Rng& token_rng) {
  std::vector<WorldBox> boxes;
  boxes.reserve(objects.size());
  for (const Actor* a : objects) {
    WorldBox b;
    b.present = exists_at(*a, t_img) && exists_at(*a, t_pc);
    const ActorState st = state_at(*a, t_img);
    b.center = {st.p.x(), st.p.y(), centre_z(*a)};
    b.l = a->l;
    b.w = a->w;
    b.h = a->h;
    b.yaw = st.yaw;
    boxes.push_back(b);
  }
  SideLabels out;
  out.views = compute_visibility(boxes, cam, params);
  out.seen.assign(objects.size(), 0);
  out.token.assign(objects.size(), std::string());
  for (size_t i = 0; i < objects.size(); ++i) {
    const ObjectView& v = out.views[i];
    if (!v.visible) continue;
    const Actor& a = *objects[i];
    const SensorBox pc = perturb(sensor_box(w2s_pc, a, state_at(a, t_pc)), noise, noise_rng);
    const SensorBox img = perturb(sensor_box(w2s_img, a, state_at(a, t_img)), noise, noise_rng);
    const int occ = occluded_state(v.covered), trunc = truncated_state(v.truncated);
    auto lp = make_label(pc, a.type, k, lidar_to_camera, cam.width, cam.height, occ, trunc);
    auto li = make_label(img, a.type, k, lidar_to_camera, cam.width, cam.height, occ, trunc);
    if (!lp || !li) continue;  // the noisy box left the image: the annotator skipped it
    lp->track_id = *tracks[i];
    li->track_id = *tracks[i];
    lp->token = token_rng.uuid();
    li->token = token_rng.uuid();
    out.token[i] = lp->token;
    out.seen[i] = 1;
    out.at_pc.push_back(std::move(*lp));
    out.at_img.push_back(std::move(*li));
  }
  return out;
}

}  // namespace

SensorBox sensor_box(const geom::Rigid3& w2s, const Actor& a, const ActorState& st) {
  SensorBox b;
  b.center = w2s * Eigen::Vector3d(st.p.x(), st.p.y(), centre_z(a));
  b.yaw = geom::wrap_angle(st.yaw + geom::yaw_of(w2s.R));
  b.l = a.l;
  b.w = a.w;
  b.h = a.h;
  return b;
}

spd::SystemErrorOffset system_error_offset(const SequenceScene& s, double t) {
  const geom::Rigid3 l2w_true = s.ego_lidar_to_world(t);
  const geom::Rigid3 l2w_written = s.bias * l2w_true;
  const Eigen::Vector3d q(s.location->layout.center.x(), s.location->layout.center.y(), 0.0);
  const Eigen::Vector3d err = l2w_true.inverse() * q - l2w_written.inverse() * q;
  return {err.x(), err.y()};
}

SequenceRecords make_sequence_records(const SequenceScene& s, const LabelNoise& noise, uint64_t seed) {
  Rng noise_rng(seed_of({seed, static_cast<uint64_t>(s.index), 2}));
  Rng token_rng(seed_of({seed, static_cast<uint64_t>(s.index), 3}));
  const auto& tl = s.timeline;
  const VehicleRig& vr = s.vehicle_rig;
  const RoadsideRig& rr = s.roadside_rig;
  const std::string& loc = s.location->layout.name;
  SequenceRecords out;

  std::vector<const Actor*> actors, actors_and_ego;
  std::vector<const std::string*> veh_tracks, inf_tracks;
  for (const auto& sa : s.actors) {
    actors.push_back(&sa.actor);
    actors_and_ego.push_back(&sa.actor);
    veh_tracks.push_back(&sa.veh_track);
    inf_tracks.push_back(&sa.inf_track);
  }
  actors_and_ego.push_back(&s.ego_body);
  inf_tracks.push_back(&s.ego_inf_track);

  // ---- vehicle side ----
  std::vector<std::vector<std::string>> veh_token;
  for (const auto& f : tl.vehicle) {
    const double t_pc = tl.seconds(f.pc_ts), t_img = tl.seconds(f.img_ts);
    const geom::Rigid3 l2w_pc = s.ego_lidar_to_world(t_pc);
    const geom::Rigid3 l2w_img = s.ego_lidar_to_world(t_img);
    const Camera cam = make_camera(vr.intrinsics, vr.lidar_to_camera * l2w_img.inverse(), vr.width, vr.height);
    ViewParams params;
    params.range = kEgoRange;
    params.sensor_xy = l2w_img.t.head<2>();
    SideLabels sl = label_view(actors, veh_tracks, cam, params, vr.intrinsics, vr.lidar_to_camera,
                               l2w_pc.inverse(), l2w_img.inverse(), t_pc, t_img, noise, noise_rng, token_rng);
    spd::VehicleFrame v;
    v.frame_id = f.frame_id;
    v.sequence_id = s.id;
    v.image_path = side_path("image", f.frame_id, ".jpg");
    v.pointcloud_path = side_path("velodyne", f.frame_id, ".pcd");
    v.calib_camera_intrinsic_path = side_path("calib/camera_intrinsic", f.frame_id, ".json");
    v.calib_lidar_to_camera_path = side_path("calib/lidar_to_camera", f.frame_id, ".json");
    v.calib_lidar_to_novatel_path = side_path("calib/lidar_to_novatel", f.frame_id, ".json");
    v.calib_novatel_to_world_path = side_path("calib/novatel_to_world", f.frame_id, ".json");
    v.label_camera_std_path = side_path("label/camera", f.frame_id, ".json");
    v.label_lidar_std_path = side_path("label/lidar", f.frame_id, ".json");
    v.intersection_loc = loc;
    v.image_timestamp = f.img_ts;
    v.pointcloud_timestamp = f.pc_ts;
    v.start_frame_id = tl.vehicle.front().frame_id;
    v.end_frame_id = tl.vehicle.back().frame_id;
    v.num_frames = static_cast<int>(tl.vehicle.size());
    v.calib.intrinsics = vr.intrinsics;
    v.calib.lidar_to_camera = vr.lidar_to_camera;
    v.calib.lidar_to_novatel = vr.lidar_to_novatel;
    v.calib.novatel_to_world = s.bias * novatel_to_world(vr, l2w_pc);
    v.labels_lidar = std::move(sl.at_pc);
    v.labels_camera = std::move(sl.at_img);
    out.vehicle.push_back(std::move(v));
    out.veh_seen.push_back(std::move(sl.seen));
    veh_token.push_back(std::move(sl.token));
  }

  // ---- roadside ----
  const geom::Rigid3 w2vl = rr.virtuallidar_to_world.inverse();
  const Camera icam = make_camera(rr.intrinsics, rr.virtuallidar_to_camera * w2vl, rr.width, rr.height);
  std::vector<std::vector<std::string>> inf_token;
  std::vector<std::vector<ObjectView>> inf_views;
  for (const auto& f : tl.infra) {
    const double t_pc = tl.seconds(f.pc_ts), t_img = tl.seconds(f.img_ts);
    ViewParams params;
    params.range = rr.range;
    params.sensor_xy = rr.virtuallidar_to_world.t.head<2>();
    SideLabels sl = label_view(actors_and_ego, inf_tracks, icam, params, rr.intrinsics,
                               rr.virtuallidar_to_camera, w2vl, w2vl, t_pc, t_img, noise, noise_rng,
                               token_rng);
    spd::InfraFrame r;
    r.frame_id = f.frame_id;
    r.sequence_id = s.id;
    r.image_path = side_path("image", f.frame_id, ".jpg");
    r.pointcloud_path = side_path("velodyne", f.frame_id, ".pcd");
    r.calib_camera_intrinsic_path = side_path("calib/camera_intrinsic", f.frame_id, ".json");
    r.calib_virtuallidar_to_camera_path = side_path("calib/virtuallidar_to_camera", f.frame_id, ".json");
    r.calib_virtuallidar_to_world_path = side_path("calib/virtuallidar_to_world", f.frame_id, ".json");
    r.label_camera_std_path = side_path("label/camera", f.frame_id, ".json");
    r.label_lidar_std_path = side_path("label/virtuallidar", f.frame_id, ".json");
    r.intersection_loc = loc;
    r.camera_ip = s.location->mount.camera_ip;
    r.camera_id = s.location->mount.camera_id;
    r.lidar_id = s.location->mount.lidar_id;
    r.image_timestamp = f.img_ts;
    r.pointcloud_timestamp = f.pc_ts;
    r.valid_frames_splits = tl.infra_runs;
    r.num_frames = static_cast<int>(tl.infra.size());
    r.calib.intrinsics = rr.intrinsics;
    r.calib.virtuallidar_to_camera = rr.virtuallidar_to_camera;
    r.calib.virtuallidar_to_world = rr.virtuallidar_to_world;
    r.labels_virtuallidar = std::move(sl.at_pc);
    r.labels_camera = std::move(sl.at_img);
    out.infra.push_back(std::move(r));
    sl.seen.pop_back();  // the ego body: not a cooperative object
    sl.token.pop_back();
    out.inf_seen.push_back(std::move(sl.seen));
    inf_token.push_back(std::move(sl.token));
    sl.views.pop_back();
    inf_views.push_back(std::move(sl.views));
  }

  // ---- cooperative: the union, in the vehicle LiDAR frame at the vehicle point-cloud time ----
  out.coop_token.assign(tl.vehicle.size(), std::vector<std::string>(s.actors.size()));
  for (size_t i = 0; i < tl.vehicle.size(); ++i) {
    const int j = tl.pair_of_vehicle[i];
    if (j < 0) continue;
    const size_t ju = static_cast<size_t>(j);
    const auto& vf = tl.vehicle[i];
    const auto& inf = tl.infra[ju];
    const double t_pc = tl.seconds(vf.pc_ts);
    const geom::Rigid3 w2l = s.ego_lidar_to_world(t_pc).inverse();
    spd::CoopPair p;
    p.vehicle_frame = vf.frame_id;
    p.infrastructure_frame = inf.frame_id;
    p.vehicle_sequence = s.id;
    p.infrastructure_sequence = s.id;
    p.system_error_offset = system_error_offset(s, t_pc);
    const spd::VehicleFrame& vrec = out.vehicle[i];
    for (size_t a = 0; a < s.actors.size(); ++a) {
      const Actor& act = s.actors[a].actor;
      if (!exists_at(act, t_pc)) continue;
      const bool ve = out.veh_seen[i][a] != 0;
      const bool ie = out.inf_seen[ju][a] != 0;
      if (!ve && !ie) continue;
      const SensorBox b = perturb(sensor_box(w2l, act, state_at(act, t_pc)), noise, noise_rng);
      spd::CoopLabel c;
      c.type = act.type;
      c.center = b.center;
      c.yaw = b.yaw;
      c.l = b.l;
      c.w = b.w;
      c.h = b.h;
      // The box in the vehicle image when it projects there; all zeros when it does not (an
      // object only the roadside saw, behind or beside the ego).
      if (const auto b2 = label_box_2d(vr.intrinsics, vr.lidar_to_camera, c, vr.width, vr.height)) c.box2d = *b2;
      c.alpha = kitti_alpha(vr.lidar_to_camera, c.center, c.yaw);
      if (ve) {
        for (const auto& l : vrec.labels_lidar)
          if (l.token == veh_token[i][a]) {
            c.occluded_state = l.occluded_state;
            c.truncated_state = l.truncated_state;
          }
      } else {
        // Seen from the roadside only: the states of the roadside view it came from.
        c.occluded_state = occluded_state(inf_views[ju][a].covered);
        c.truncated_state = truncated_state(inf_views[ju][a].truncated);
      }
      c.from_side = ve && ie ? spd::FromSide::Coop : (ve ? spd::FromSide::Veh : spd::FromSide::Inf);
      c.track_id = s.actors[a].coop_track;
      c.veh_pointcloud_timestamp = vf.pc_ts;
      c.inf_pointcloud_timestamp = inf.pc_ts;
      c.veh_frame_id = vf.frame_id;
      c.inf_frame_id = inf.frame_id;
      c.veh_track_id = ve ? s.actors[a].veh_track : "-1";
      c.inf_track_id = ie ? s.actors[a].inf_track : "-1";
      c.veh_token = ve ? veh_token[i][a] : "-1";
      c.inf_token = ie ? inf_token[ju][a] : "-1";
      // As in the real sample, the cooperative token is the token of the side label it came
      // from (the vehicle's when both saw it).
      c.token = ve ? c.veh_token : c.inf_token;
      out.coop_token[i][a] = c.token;
      p.labels.push_back(std::move(c));
    }
    out.coop.push_back(std::move(p));
  }
  return out;
}

}  // namespace covlm::synth
