#include "builder/synth/media_jobs.h"

#include <set>

namespace covlm::synth {
namespace {

RenderObject render_object(const Actor& a, double t) {
  const ActorState st = state_at(a, t);
  RenderObject o;
  o.type = a.type;
  o.center_world = {st.p.x(), st.p.y(), centre_z(a)};
  o.l = a.l;
  o.w = a.w;
  o.h = a.h;
  o.yaw_world = st.yaw;
  o.colour_seed = a.colour_seed;
  return o;
}

}  // namespace

void add_media_jobs(const SynthOptions& o, const SequenceScene& s, const SequenceRecords& r,
                    std::vector<RenderJob>& renders, std::vector<CloudJob>& clouds) {
  const auto& tl = s.timeline;
  const std::set<std::string> keys(s.key_frames.begin(), s.key_frames.end());
  std::set<size_t> infra_keys;
  for (size_t i = 0; i < tl.vehicle.size(); ++i)
    if (keys.count(tl.vehicle[i].frame_id) && tl.pair_of_vehicle[i] >= 0)
      infra_keys.insert(static_cast<size_t>(tl.pair_of_vehicle[i]));
  const VehicleRig& vr = s.vehicle_rig;
  const RoadsideRig& rr = s.roadside_rig;

  for (size_t i = 0; i < tl.vehicle.size(); ++i) {
    const auto& f = tl.vehicle[i];
    const double t_pc = tl.seconds(f.pc_ts), t_img = tl.seconds(f.img_ts);
    const bool render = o.images == ImageMode::All || (o.images == ImageMode::KeyFrames && keys.count(f.frame_id));
    if (render) {
      RenderJob job;
      job.path = "vehicle-side/" + r.vehicle[i].image_path;
      job.layout = s.location->layout;
      for (const auto& a : s.actors)
        if (exists_at(a.actor, t_img)) job.objects.push_back(render_object(a.actor, t_img));
      job.camera = make_camera(vr.intrinsics, vr.lidar_to_camera * s.ego_lidar_to_world(t_img).inverse(),
                               vr.width, vr.height);
      job.signal_phase = s.ego.signal.render_phase(t_img);
      renders.push_back(std::move(job));
    }
    const geom::Rigid3 w2l = s.ego_lidar_to_world(t_pc).inverse();
    std::vector<SensorBox> seen;
    for (size_t a = 0; a < s.actors.size(); ++a)
      if (r.veh_seen[i][a]) seen.push_back(sensor_box(w2l, s.actors[a].actor, state_at(s.actors[a].actor, t_pc)));
    clouds.push_back({"vehicle-side/" + r.vehicle[i].pointcloud_path, std::move(seen), -kLidarHeight,
                        seed_of({o.seed, static_cast<uint64_t>(s.index), 5, i})});
  }

  const geom::Rigid3 w2vl = rr.virtuallidar_to_world.inverse();
  const Camera icam = make_camera(rr.intrinsics, rr.virtuallidar_to_camera * w2vl, rr.width, rr.height);
  for (size_t j = 0; j < tl.infra.size(); ++j) {
    const auto& f = tl.infra[j];
    const double t_pc = tl.seconds(f.pc_ts), t_img = tl.seconds(f.img_ts);
    const bool render = o.images == ImageMode::All || (o.images == ImageMode::KeyFrames && infra_keys.count(j));
    if (render) {
      RenderJob job;
      job.path = "infrastructure-side/" + r.infra[j].image_path;
      job.layout = s.location->layout;
      for (const auto& a : s.actors)
        if (exists_at(a.actor, t_img)) job.objects.push_back(render_object(a.actor, t_img));
      job.objects.push_back(render_object(s.ego_body, t_img));
      job.camera = icam;
      job.signal_phase = s.ego.signal.render_phase(t_img);
      renders.push_back(std::move(job));
    }
    std::vector<SensorBox> seen;
    for (size_t a = 0; a < s.actors.size(); ++a)
      if (r.inf_seen[j][a]) seen.push_back(sensor_box(w2vl, s.actors[a].actor, state_at(s.actors[a].actor, t_pc)));
    seen.push_back(sensor_box(w2vl, s.ego_body, state_at(s.ego_body, t_pc)));
    clouds.push_back({"infrastructure-side/" + r.infra[j].pointcloud_path, std::move(seen),
                        -rr.virtuallidar_to_world.t.z(), seed_of({o.seed, static_cast<uint64_t>(s.index), 7, j})});
  }
}

}  // namespace covlm::synth
