// Typed records of a V2X-Seq-SPD tree (docs/spd-format.md; ../shared/spec/v2x-seq-spd-format.md).
// Ids stay strings as on disk ("000009", "0000"); timestamps become integer microseconds.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "builder/geometry/rigid.h"

namespace covlm::spd {

// The 10 SPD classes, in the order of the official README.
enum class ObjectClass : uint8_t {
  Car, Truck, Van, Bus, Pedestrian, Cyclist, Tricyclist, Motorcyclist, Barrowlist, TrafficCone
};
inline constexpr int kNumClasses = 10;
std::string_view class_name(ObjectClass c);
// Case-insensitive, as DAIR-V2X lowercases `type` before its lookup.
std::optional<ObjectClass> parse_class(std::string_view s);

struct Box2D {
  double xmin = 0, ymin = 0, xmax = 0, ymax = 0;
};

// One box of a per-side label file (label/lidar, label/camera, label/virtuallidar).
struct Label {
  std::string token;
  ObjectClass type = ObjectClass::Car;
  std::string track_id;
  int truncated_state = 0;
  int occluded_state = 0;
  double alpha = 0;
  Box2D box2d;
  double h = 0, w = 0, l = 0;    // 3d_dimensions, metres; l along the heading
  Eigen::Vector3d center{0, 0, 0};  // 3d_location: geometric box centre in the LiDAR frame
  double yaw = 0;                // rotation about +z from +x, radians
};

enum class FromSide : uint8_t { Veh, Inf, Coop };
std::string_view from_side_name(FromSide s);
std::optional<FromSide> parse_from_side(std::string_view s);

// A cooperative label: the per-side keys plus who saw it, in the vehicle LiDAR frame.
struct CoopLabel : Label {
  FromSide from_side = FromSide::Veh;
  int64_t veh_pointcloud_timestamp = 0;
  int64_t inf_pointcloud_timestamp = 0;
  std::string veh_frame_id, inf_frame_id;
  std::string veh_track_id = "-1", inf_track_id = "-1";  // "-1": that side did not see it
  std::string veh_token = "-1", inf_token = "-1";
};

struct Intrinsics {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::vector<double> D;   // cam_D, usually 5 values; empty when absent
  bool from_P = false;     // read from a 3x4 `P` rather than `cam_K`
};

struct VehicleCalib {
  Intrinsics intrinsics;
  geom::Rigid3 lidar_to_camera;
  geom::Rigid3 lidar_to_novatel;
  geom::Rigid3 novatel_to_world;  // the ego pose
};

struct InfraCalib {
  Intrinsics intrinsics;
  // Not a rotation in the release: the authors' combined 3x3 (det about 0.83), used as it is.
  geom::Affine3 virtuallidar_to_camera;
  geom::Rigid3 virtuallidar_to_world;
};

// Paths exactly as written in data_info.json, relative to the side folder.
struct VehicleFrame {
  std::string frame_id, sequence_id;
  std::string image_path, pointcloud_path;
  std::string calib_camera_intrinsic_path, calib_lidar_to_camera_path,
      calib_lidar_to_novatel_path, calib_novatel_to_world_path;
  std::string label_camera_std_path, label_lidar_std_path;
  std::string intersection_loc;
  int64_t image_timestamp = 0, pointcloud_timestamp = 0;
  std::string start_frame_id, end_frame_id;
  int num_frames = 0;
  VehicleCalib calib;
  std::vector<Label> labels_lidar, labels_camera;
  // Filled by the reader (not part of data_info.json): whether image_path and pointcloud_path
  // exist. Trees may carry images at key frames only, so absence is not a problem.
  bool image_present = false, pointcloud_present = false;
  // Filled by the reader: some problem concerns this frame (its record, one of its files, its
  // id, its timestamps). A build that allows problems leaves such frames out.
  bool has_problems = false;
};

struct FrameRange {
  std::string start_frame_id, end_frame_id;
};

struct InfraFrame {
  std::string frame_id, sequence_id;
  std::string image_path, pointcloud_path;
  std::string calib_camera_intrinsic_path, calib_virtuallidar_to_camera_path,
      calib_virtuallidar_to_world_path;
  std::string label_camera_std_path, label_lidar_std_path;
  std::string intersection_loc;
  std::string camera_ip, camera_id, lidar_id;
  int64_t image_timestamp = 0, pointcloud_timestamp = 0;
  std::vector<FrameRange> valid_frames_splits;
  int num_frames = 0;
  InfraCalib calib;
  std::vector<Label> labels_virtuallidar, labels_camera;
  // Filled by the reader, as for VehicleFrame.
  bool image_present = false, pointcloud_present = false;
  bool has_problems = false;
};

struct SystemErrorOffset {
  double delta_x = 0, delta_y = 0;
};

struct CoopPair {
  std::string vehicle_frame, infrastructure_frame;
  std::string vehicle_sequence, infrastructure_sequence;
  SystemErrorOffset system_error_offset;
  std::vector<CoopLabel> labels;  // cooperative/label/{vehicle_frame}.json
  bool has_problems = false;      // as for VehicleFrame (the record, the label file, references)
};

// A problem found while reading: which file, which field, what was expected.
struct Problem {
  std::string file;   // relative to the dataset root
  std::string field;  // JSON path such as "[3].3d_location.x"; empty for whole-file problems
  std::string message;
};
std::string to_string(const Problem& p);

// Something the release has and the reader handles by a documented rule instead of reporting
// a problem (docs/spd-reader.md, "Handled, not problems"): how often, and where first.
struct ReaderNote {
  std::string what;   // a stable name such as "duplicate track_id (later boxes dropped)"
  size_t count = 0;
  std::string first;  // "file: field" of the first occurrence, in problem order
};

// What --label-fixes did: the file, its SHA-256, and how many of its entries found their token.
struct LabelFixReport {
  std::string file, sha256;  // empty when no fixes file was given
  size_t entries = 0, applied = 0, not_found = 0;
};

struct Dataset {
  std::string root;
  std::vector<VehicleFrame> vehicle;  // data_info.json order
  std::vector<InfraFrame> infra;
  std::vector<CoopPair> coop;
  std::vector<std::string> maps;      // map names found under maps/ (without .json)
  std::unordered_map<std::string, size_t> vehicle_index;  // frame id -> position
  std::unordered_map<std::string, size_t> infra_index;
  std::unordered_map<std::string, size_t> coop_index;     // vehicle frame id -> position
  std::vector<Problem> problems;      // every problem, in a deterministic order
  std::vector<ReaderNote> notes;      // handled by rule, not problems; deterministic order
  LabelFixReport label_fixes;

  const VehicleFrame* find_vehicle(const std::string& id) const;
  const InfraFrame* find_infra(const std::string& id) const;
  const CoopPair* find_coop(const std::string& vehicle_frame) const;
};

}  // namespace covlm::spd
