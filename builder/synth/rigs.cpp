#include "builder/synth/rigs.h"

#include <cmath>
#include <numbers>

namespace covlm::synth {
namespace {

// LiDAR-style axes (x forward, y left, z up) to OpenCV camera axes (x right, y down, z forward),
// then a downward pitch about the camera x axis.
Eigen::Matrix3d lidar_axes_to_camera(double pitch_down) {
  Eigen::Matrix3d base;
  base << 0, -1, 0,  //
      0, 0, -1,      //
      1, 0, 0;
  // Maps the pitched optical axis (cos p, 0, -sin p) of the LiDAR frame onto camera +z.
  const Eigen::Matrix3d pitch =
      Eigen::AngleAxisd(pitch_down, Eigen::Vector3d::UnitX()).toRotationMatrix();
  return pitch * base;
}

spd::Intrinsics intrinsics(double f_at_1920, int width, int height) {
  spd::Intrinsics k;
  const double scale = width / 1920.0;
  // The principal point sits a little off the image centre, as in real calibrations, so code
  // that assumes cx = W/2 shows up in tests.
  k.K << f_at_1920 * scale, 0, 0.4948 * width,  //
      0, f_at_1920 * scale, 0.5046 * height,    //
      0, 0, 1;
  // The images are rendered with a pinhole model, so the distortion is zero.
  k.D = {0.0, 0.0, 0.0, 0.0, 0.0};
  return k;
}

}  // namespace

VehicleRig vehicle_rig(int width, int height) {
  VehicleRig rig;
  rig.width = width;
  rig.height = height;
  rig.intrinsics = intrinsics(2000.0, width, height);
  // The camera sits behind the windscreen, 1.0 m ahead of and 0.35 m below the roof LiDAR,
  // pitched down by 1.5 degrees.
  const Eigen::Vector3d cam_in_lidar(1.0, 0.0, -0.35);
  rig.lidar_to_camera.R = lidar_axes_to_camera(1.5 * std::numbers::pi / 180.0);
  rig.lidar_to_camera.t = -(rig.lidar_to_camera.R * cam_in_lidar);
  // NovAtel axes parallel to the LiDAR's; the LiDAR is 0.9 m ahead and 1.0 m above it.
  rig.lidar_to_novatel.R = Eigen::Matrix3d::Identity();
  rig.lidar_to_novatel.t = {0.9, 0.0, 1.0};
  return rig;
}

RoadsideRig roadside_rig(const Location& loc, int width, int height) {
  RoadsideRig rig;
  rig.width = width;
  rig.height = height;
  rig.intrinsics = intrinsics(1350.0, width, height);
  const RoadLayout& L = loc.layout;
  const double corner = road_half_width(L) + 2.0;
  const Eigen::Vector2d pole = arm_point(L, loc.mount.corner, corner, corner);
  const Eigen::Vector2d to_centre = L.center - pole;
  const double yaw = std::atan2(to_centre.y(), to_centre.x()) + loc.mount.look_offset;
  // The virtual LiDAR stands at the foot of the pole, 1 m above the ground, looking along +x
  // (towards the junction), z up: the infrastructure BEV range [0, 102.4] x [-51.2, 51.2].
  constexpr double kVirtualLidarHeight = 1.0;
  rig.virtuallidar_to_world.R = geom::rot_z(yaw);
  rig.virtuallidar_to_world.t = {pole.x(), pole.y(), kVirtualLidarHeight};
  const Eigen::Vector3d cam_in_vl(0.0, 0.0, loc.mount.height - kVirtualLidarHeight);
  rig.virtuallidar_to_camera.R = lidar_axes_to_camera(loc.mount.pitch_down);
  rig.virtuallidar_to_camera.t = -(rig.virtuallidar_to_camera.R * cam_in_vl);
  return rig;
}

geom::Rigid3 lidar_to_world(const Eigen::Vector2d& xy, double yaw) {
  return {geom::rot_z(yaw), {xy.x(), xy.y(), kLidarHeight}};
}

geom::Rigid3 novatel_to_world(const VehicleRig& rig, const geom::Rigid3& l2w) {
  return l2w * rig.lidar_to_novatel.inverse();
}

Camera make_camera(const spd::Intrinsics& k, const geom::Rigid3& world_to_camera, int width,
                   int height) {
  Camera c;
  c.K = k.K;
  c.world_to_camera = world_to_camera;
  c.width = width;
  c.height = height;
  return c;
}

}  // namespace covlm::synth
