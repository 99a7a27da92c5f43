// The SPD transform chain (format spec §3.4, §3.5), in one place so every layer agrees.
#pragma once

#include <optional>

#include "builder/spd/types.h"

namespace covlm::spd {

// Vehicle LiDAR -> world = novatel_to_world o lidar_to_novatel.
geom::Rigid3 vehicle_lidar_to_world(const VehicleCalib& c);
inline geom::Rigid3 world_to_vehicle_lidar(const VehicleCalib& c) {
  return vehicle_lidar_to_world(c).inverse();
}
inline const geom::Rigid3& infra_lidar_to_world(const InfraCalib& c) { return c.virtuallidar_to_world; }

// The SPD rule: p_veh = T_world->vehlidar(T_invlidar->world(p_inf)) + [delta_x, delta_y, 0].
// The offset is added in the vehicle LiDAR frame after the full transform (unlike DAIR-V2X-C).
geom::Rigid3 infra_lidar_to_vehicle_lidar(const InfraCalib& inf, const VehicleCalib& veh,
                                          const SystemErrorOffset& offset);

// A LiDAR-frame point to pixels through lidar_to_camera and K; nullopt behind the camera.
// lidar_to_camera is rigid on the vehicle side and a general 3x3 on the roadside (geom::Affine3).
std::optional<Eigen::Vector2d> project_to_image(const Intrinsics& k,
                                                const geom::Affine3& lidar_to_camera,
                                                const Eigen::Vector3d& p_lidar);

// The pixel rectangle spanned by a label's 8 corners; nullopt if any corner is behind the camera.
std::optional<Box2D> project_box(const Intrinsics& k, const geom::Affine3& lidar_to_camera,
                                 const Label& label);

}  // namespace covlm::spd
