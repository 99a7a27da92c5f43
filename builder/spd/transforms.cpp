#include "builder/spd/transforms.h"

#include <algorithm>
#include <limits>

namespace covlm::spd {

geom::Rigid3 vehicle_lidar_to_world(const VehicleCalib& c) {
  return c.novatel_to_world * c.lidar_to_novatel;
}

geom::Rigid3 infra_lidar_to_vehicle_lidar(const InfraCalib& inf, const VehicleCalib& veh,
                                          const SystemErrorOffset& offset) {
  geom::Rigid3 T = world_to_vehicle_lidar(veh) * infra_lidar_to_world(inf);
  T.t += Eigen::Vector3d(offset.delta_x, offset.delta_y, 0.0);
  return T;
}

std::optional<Eigen::Vector2d> project_to_image(const Intrinsics& k,
                                                const geom::Affine3& lidar_to_camera,
                                                const Eigen::Vector3d& p_lidar) {
  return geom::project_camera_point(k.K, lidar_to_camera * p_lidar);
}

std::optional<Box2D> project_box(const Intrinsics& k, const geom::Affine3& lidar_to_camera,
                                 const Label& label) {
  Box2D b{std::numeric_limits<double>::max(), std::numeric_limits<double>::max(),
          std::numeric_limits<double>::lowest(), std::numeric_limits<double>::lowest()};
  for (const auto& c : geom::box_corners(label.center, label.l, label.w, label.h, label.yaw)) {
    auto px = project_to_image(k, lidar_to_camera, c);
    if (!px) return std::nullopt;
    b.xmin = std::min(b.xmin, px->x());
    b.ymin = std::min(b.ymin, px->y());
    b.xmax = std::max(b.xmax, px->x());
    b.ymax = std::max(b.ymax, px->y());
  }
  return b;
}

}  // namespace covlm::spd
