// Turning a true box into an SPD label: the annotation noise model and the per-label fields
// (alpha, 2d_box, occluded/truncated states).
#pragma once

#include <optional>
#include <string>

#include "builder/spd/types.h"
#include "builder/util/rng.h"

namespace covlm::synth {

// Independent per label (each side, each timestamp, and the cooperative box have their own
// draws). All zero with --noise off.
struct LabelNoise {
  double position_sigma = 0.0;  // metres, x and y
  double z_sigma = 0.0;         // metres
  double yaw_sigma = 0.0;       // radians
  double size_sigma = 0.0;      // relative (0.03 = 3 %)
};
LabelNoise default_label_noise();  // 0.15 m, 0.05 m, 2 degrees, 3 %

// A true box in a sensor (LiDAR or virtual LiDAR) frame.
struct SensorBox {
  Eigen::Vector3d center{0, 0, 0};
  double l = 0, w = 0, h = 0, yaw = 0;
};

// The box with annotation noise applied.
SensorBox perturb(const SensorBox& truth, const LabelNoise& noise, Rng& rng);

// KITTI observation angle: the camera-frame yaw (rotation_y) minus the ray angle to the centre.
double kitti_alpha(const geom::Rigid3& lidar_to_camera, const Eigen::Vector3d& center, double yaw);

// A complete label for `box` seen by a camera, or nullopt when the box does not project into
// the image (label_box_2d). Token and track id are the caller's.
std::optional<spd::Label> make_label(const SensorBox& box, spd::ObjectClass type,
                                     const spd::Intrinsics& k, const geom::Rigid3& lidar_to_camera,
                                     int width, int height, int occluded, int truncated);

}  // namespace covlm::synth
