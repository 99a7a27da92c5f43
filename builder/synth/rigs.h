// Sensor rigs and their calibration: the ego vehicle's LiDAR, NovAtel and front camera, and each
// intersection's roadside camera with its virtual LiDAR frame. Extrinsics are constant per
// vehicle and per intersection (format spec §3.3), rotations exactly orthonormal.
#pragma once

#include "builder/geometry/rigid.h"
#include "builder/spd/types.h"
#include "builder/synth/locations.h"
#include "builder/synth/render.h"

namespace covlm::synth {

// The vehicle LiDAR is x forward, y left, z up, this high above the ground.
inline constexpr double kLidarHeight = 1.7;

struct VehicleRig {
  spd::Intrinsics intrinsics;
  geom::Rigid3 lidar_to_camera;
  geom::Rigid3 lidar_to_novatel;
  int width = 1920, height = 1080;
};

struct RoadsideRig {
  spd::Intrinsics intrinsics;
  geom::Rigid3 virtuallidar_to_camera;
  geom::Rigid3 virtuallidar_to_world;
  int width = 1920, height = 1080;
  double range = 110.0;  // labelling range of the roadside view, metres
};

// Intrinsics scale with the image: fx = fy = 2000 at 1920 pixels wide on the ego camera.
VehicleRig vehicle_rig(int width, int height);
RoadsideRig roadside_rig(const Location& loc, int width, int height);

// The true vehicle LiDAR -> world transform of an ego pose on flat ground.
geom::Rigid3 lidar_to_world(const Eigen::Vector2d& xy, double yaw);
// novatel_to_world that, chained with the rig's lidar_to_novatel, gives `lidar_to_world`.
geom::Rigid3 novatel_to_world(const VehicleRig& rig, const geom::Rigid3& lidar_to_world);

Camera make_camera(const spd::Intrinsics& k, const geom::Rigid3& world_to_camera, int width,
                   int height);

}  // namespace covlm::synth
