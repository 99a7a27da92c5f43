#include "builder/spd/writer.h"

#include <fstream>
#include <stdexcept>

namespace covlm::spd {
namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

namespace {

ojson matrix_rows(const Eigen::Matrix3d& R) {
  ojson rows = ojson::array();
  for (int r = 0; r < 3; ++r) rows.push_back({R(r, 0), R(r, 1), R(r, 2)});
  return rows;
}

ojson translation(const Eigen::Vector3d& t, const WriteVariants& v) {
  if (v.flat_translation) return {t.x(), t.y(), t.z()};
  return ojson::array({ojson::array({t.x()}), ojson::array({t.y()}), ojson::array({t.z()})});
}

void label_common(ojson& j, const Label& l, const WriteVariants& v) {
  j["token"] = l.token;
  j["type"] = std::string(class_name(l.type));
  j["track_id"] = l.track_id;
  j["truncated_state"] = l.truncated_state;
  j["occluded_state"] = l.occluded_state;
  j["alpha"] = l.alpha;
  j["2d_box"] = {{"xmin", l.box2d.xmin}, {"ymin", l.box2d.ymin}, {"xmax", l.box2d.xmax},
                 {"ymax", l.box2d.ymax}};
  if (v.dimensions_lwh)
    j["3d_dimensions"] = {{"l", l.l}, {"w", l.w}, {"h", l.h}};
  else
    j["3d_dimensions"] = {{"h", l.h}, {"w", l.w}, {"l", l.l}};
  j["3d_location"] = {{"x", l.center.x()}, {"y", l.center.y()}, {"z", l.center.z()}};
  j["rotation"] = l.yaw;
}

std::string dump(const ojson& j) { return j.dump(); }

}  // namespace

ojson label_to_json(const Label& l, const WriteVariants& v) {
  ojson j = ojson::object();
  label_common(j, l, v);
  if (v.extra_keys) j["covlm_extra"] = {{"note", "ignored by readers"}};
  return j;
}

ojson coop_label_to_json(const CoopLabel& l, const WriteVariants& v) {
  ojson j = ojson::object();
  label_common(j, l, v);
  j["from_side"] = std::string(from_side_name(l.from_side));
  j["veh_pointcloud_timestamp"] = std::to_string(l.veh_pointcloud_timestamp);
  j["inf_pointcloud_timestamp"] = std::to_string(l.inf_pointcloud_timestamp);
  j["veh_frame_id"] = l.veh_frame_id;
  j["inf_frame_id"] = l.inf_frame_id;
  j["veh_track_id"] = l.veh_track_id;
  j["inf_track_id"] = l.inf_track_id;
  j["veh_token"] = l.veh_token;
  j["inf_token"] = l.inf_token;
  if (v.extra_keys) j["covlm_extra"] = 1;
  return j;
}

ojson rigid_to_json(const geom::Affine3& T, const WriteVariants& v) {
  ojson j = ojson::object();
  j["rotation"] = matrix_rows(T.A);
  j["translation"] = translation(T.t, v);
  if (v.extra_keys) j["relative_error"] = {{"delta_x", 0.0}, {"delta_y", 0.0}};
  return j;
}

ojson intrinsics_to_json(const Intrinsics& k, const WriteVariants& v) {
  ojson j = ojson::object();
  j["cam_D"] = k.D;
  if (v.intrinsics_as_P) {
    j["P"] = {k.K(0, 0), k.K(0, 1), k.K(0, 2), 0.0, k.K(1, 0), k.K(1, 1),
              k.K(1, 2), 0.0, k.K(2, 0), k.K(2, 1), k.K(2, 2), 0.0};
  } else {
    j["cam_K"] = {k.K(0, 0), k.K(0, 1), k.K(0, 2), k.K(1, 0), k.K(1, 1),
                  k.K(1, 2), k.K(2, 0), k.K(2, 1), k.K(2, 2)};
  }
  if (v.extra_keys) j["width"] = 1920;
  return j;
}

ojson ros_intrinsics_to_json(const Intrinsics& k, int width, int height) {
  ojson j = ojson::object();
  j["height"] = height;
  j["width"] = width;
  j["distortion_model"] = "plumb_bob";
  j["cam_D"] = k.D;
  j["cam_K"] = {k.K(0, 0), k.K(0, 1), k.K(0, 2), k.K(1, 0), k.K(1, 1), k.K(1, 2), k.K(2, 0), k.K(2, 1), k.K(2, 2)};
  j["R"] = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0};
  j["P"] = {k.K(0, 0), k.K(0, 1), k.K(0, 2), 0.0, k.K(1, 0), k.K(1, 1),
            k.K(1, 2), 0.0, k.K(2, 0), k.K(2, 1), k.K(2, 2), 0.0};
  return j;
}

ojson vehicle_info_to_json(const VehicleFrame& f, const WriteVariants& v) {
  ojson j = ojson::object();
  j["image_path"] = f.image_path;
  j["pointcloud_path"] = f.pointcloud_path;
  j["calib_camera_intrinsic_path"] = f.calib_camera_intrinsic_path;
  j["calib_lidar_to_camera_path"] = f.calib_lidar_to_camera_path;
  j["calib_lidar_to_novatel_path"] = f.calib_lidar_to_novatel_path;
  j["calib_novatel_to_world_path"] = f.calib_novatel_to_world_path;
  j["label_camera_std_path"] = f.label_camera_std_path;
  j["label_lidar_std_path"] = f.label_lidar_std_path;
  j["intersection_loc"] = f.intersection_loc;
  j["image_timestamp"] = std::to_string(f.image_timestamp);
  j["pointcloud_timestamp"] = std::to_string(f.pointcloud_timestamp);
  j["frame_id"] = f.frame_id;
  j["start_frame_id"] = f.start_frame_id;
  j["end_frame_id"] = f.end_frame_id;
  if (v.num_frames_as_string) j["num_frames"] = std::to_string(f.num_frames);
  else j["num_frames"] = f.num_frames;
  j["sequence_id"] = f.sequence_id;
  if (v.extra_keys) j["covlm_extra"] = "x";
  return j;
}

ojson infra_info_to_json(const InfraFrame& f, const WriteVariants& v) {
  ojson j = ojson::object();
  j["image_path"] = f.image_path;
  j["pointcloud_path"] = f.pointcloud_path;
  j["calib_camera_intrinsic_path"] = f.calib_camera_intrinsic_path;
  j["calib_virtuallidar_to_camera_path"] = f.calib_virtuallidar_to_camera_path;
  j["calib_virtuallidar_to_world_path"] = f.calib_virtuallidar_to_world_path;
  j["label_camera_std_path"] = f.label_camera_std_path;
  j["label_lidar_std_path"] = f.label_lidar_std_path;
  j["intersection_loc"] = f.intersection_loc;
  j["camera_ip"] = f.camera_ip;
  j["camera_id"] = f.camera_id;
  j["lidar_id"] = f.lidar_id;
  j["image_timestamp"] = std::to_string(f.image_timestamp);
  j["pointcloud_timestamp"] = std::to_string(f.pointcloud_timestamp);
  j["frame_id"] = f.frame_id;
  ojson splits = ojson::array();
  for (const auto& r : f.valid_frames_splits)
    splits.push_back({{"start_frame_id", r.start_frame_id}, {"end_frame_id", r.end_frame_id}});
  j["valid_frames_splits"] = splits;
  if (!v.infra_without_num_frames) {
    if (v.num_frames_as_string) j["num_frames"] = std::to_string(f.num_frames);
    else j["num_frames"] = f.num_frames;
  }
  j["sequence_id"] = f.sequence_id;
  if (v.extra_keys) j["covlm_extra"] = nullptr;
  return j;
}

ojson coop_info_to_json(const CoopPair& p, const WriteVariants& v) {
  ojson j = ojson::object();
  j["vehicle_frame"] = p.vehicle_frame;
  j["infrastructure_frame"] = p.infrastructure_frame;
  j["vehicle_sequence"] = p.vehicle_sequence;
  j["infrastructure_sequence"] = p.infrastructure_sequence;
  const auto entry = [&](double d) { return v.integral_zero_offset && d == 0.0 ? ojson(0) : ojson(d); };
  j["system_error_offset"] = {{"delta_x", entry(p.system_error_offset.delta_x)},
                              {"delta_y", entry(p.system_error_offset.delta_y)}};
  if (v.extra_keys) j["covlm_extra"] = true;
  return j;
}

void write_text_file(const fs::path& path, const std::string& text) {
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(path.string() + ": cannot open for writing");
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
  out.close();
  if (!out) throw std::runtime_error(path.string() + ": write failed");
}

void write_dataset_json(const Dataset& ds, const fs::path& root, const WriteVariants& v) {
  const fs::path veh = root / "vehicle-side";
  const fs::path inf = root / "infrastructure-side";
  const fs::path coop = root / "cooperative";

  ojson veh_info = ojson::array();
  for (const auto& f : ds.vehicle) {
    veh_info.push_back(vehicle_info_to_json(f, v));
    write_text_file(veh / f.calib_camera_intrinsic_path, dump(intrinsics_to_json(f.calib.intrinsics, v)));
    write_text_file(veh / f.calib_lidar_to_camera_path, dump(rigid_to_json(f.calib.lidar_to_camera, v)));
    ojson l2n = rigid_to_json(f.calib.lidar_to_novatel, v);
    if (!v.unwrapped_lidar_to_novatel) l2n = ojson{{"transform", l2n}};
    write_text_file(veh / f.calib_lidar_to_novatel_path, dump(l2n));
    write_text_file(veh / f.calib_novatel_to_world_path, dump(rigid_to_json(f.calib.novatel_to_world, v)));
    ojson lc = ojson::array(), ll = ojson::array();
    for (const auto& l : f.labels_camera) lc.push_back(label_to_json(l, v));
    for (const auto& l : f.labels_lidar) ll.push_back(label_to_json(l, v));
    write_text_file(veh / f.label_camera_std_path, dump(lc));
    write_text_file(veh / f.label_lidar_std_path, dump(ll));
  }
  write_text_file(veh / "data_info.json", dump(veh_info));

  ojson inf_info = ojson::array();
  for (const auto& f : ds.infra) {
    inf_info.push_back(infra_info_to_json(f, v));
    write_text_file(inf / f.calib_camera_intrinsic_path,
                    dump(v.infra_ros_width > 0
                             ? ros_intrinsics_to_json(f.calib.intrinsics, v.infra_ros_width, v.infra_ros_height)
                             : intrinsics_to_json(f.calib.intrinsics, v)));
    write_text_file(inf / f.calib_virtuallidar_to_camera_path,
                    dump(rigid_to_json(f.calib.virtuallidar_to_camera, v)));
    write_text_file(inf / f.calib_virtuallidar_to_world_path,
                    dump(rigid_to_json(f.calib.virtuallidar_to_world, v)));
    ojson lc = ojson::array(), ll = ojson::array();
    for (const auto& l : f.labels_camera) lc.push_back(label_to_json(l, v));
    for (const auto& l : f.labels_virtuallidar) ll.push_back(label_to_json(l, v));
    write_text_file(inf / f.label_camera_std_path, dump(lc));
    write_text_file(inf / f.label_lidar_std_path, dump(ll));
  }
  write_text_file(inf / "data_info.json", dump(inf_info));

  ojson coop_info = ojson::array();
  for (const auto& p : ds.coop) {
    coop_info.push_back(coop_info_to_json(p, v));
    ojson labels = ojson::array();
    for (const auto& l : p.labels) labels.push_back(coop_label_to_json(l, v));
    write_text_file(coop / "label" / (p.vehicle_frame + ".json"), dump(labels));
  }
  write_text_file(coop / "data_info.json", dump(coop_info));
}

}  // namespace covlm::spd
