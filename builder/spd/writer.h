// Writes the JSON part of a V2X-Seq-SPD tree (data_info, calibration, labels) from typed records,
// in the key order and shapes of the real release. Images, point clouds and maps are the
// generator's business.
#pragma once

#include <filesystem>
#include <string>

#include "builder/spd/types.h"
#include <nlohmann/json.hpp>

namespace covlm::spd {

// The shapes the reference readers accept besides the canonical one; tests use them to prove
// the reader maps every variant to the same structs.
struct WriteVariants {
  bool flat_translation = false;          // [x, y, z] instead of [[x], [y], [z]]
  bool unwrapped_lidar_to_novatel = false;  // no "transform" wrapper
  bool intrinsics_as_P = false;           // a 3x4 "P" instead of "cam_K"
  bool num_frames_as_string = false;      // "210" instead of 210
  bool extra_keys = false;                // unknown keys the reader must ignore
  // The shapes of the authors' own files (`covlm synth --conventions real`):
  bool dimensions_lwh = false;            // 3d_dimensions keys in the order l, w, h
  bool integral_zero_offset = false;      // a zero system_error_offset entry as the integer 0
  bool infra_without_num_frames = false;  // roadside data_info records without num_frames
  // > 0: roadside intrinsics ROS-style (height, width, distortion_model, cam_D, cam_K, R, P)
  int infra_ros_width = 0, infra_ros_height = 0;
};

nlohmann::ordered_json label_to_json(const Label& l, const WriteVariants& v = {});
nlohmann::ordered_json coop_label_to_json(const CoopLabel& l, const WriteVariants& v = {});
nlohmann::ordered_json rigid_to_json(const geom::Affine3& T, const WriteVariants& v = {});
nlohmann::ordered_json intrinsics_to_json(const Intrinsics& k, const WriteVariants& v = {});
// As the roadside camera_intrinsic of the release: ROS CameraInfo keys, P = [K | 0].
nlohmann::ordered_json ros_intrinsics_to_json(const Intrinsics& k, int width, int height);
nlohmann::ordered_json vehicle_info_to_json(const VehicleFrame& f, const WriteVariants& v = {});
nlohmann::ordered_json infra_info_to_json(const InfraFrame& f, const WriteVariants& v = {});
nlohmann::ordered_json coop_info_to_json(const CoopPair& p, const WriteVariants& v = {});

// Writes `text` to `path` (creating parent folders); throws std::runtime_error naming the file.
void write_text_file(const std::filesystem::path& path, const std::string& text);

// Writes the three data_info.json files and every calibration and label file they name,
// under `root`. Frames are written in the order given (the caller sorts by frame id).
void write_dataset_json(const Dataset& ds, const std::filesystem::path& root,
                        const WriteVariants& v = {});

}  // namespace covlm::spd
