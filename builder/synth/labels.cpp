#include "builder/synth/labels.h"

#include <cmath>
#include <numbers>

#include "builder/geometry/rigid.h"
#include "builder/synth/visibility.h"

namespace covlm::synth {

LabelNoise default_label_noise() {
  return {0.15, 0.05, 2.0 * std::numbers::pi / 180.0, 0.03};
}

SensorBox perturb(const SensorBox& t, const LabelNoise& n, Rng& rng) {
  // Draw every value even when a sigma is zero, so the stream of draws does not depend on the
  // noise settings.
  SensorBox b = t;
  b.center.x() += n.position_sigma * rng.normal();
  b.center.y() += n.position_sigma * rng.normal();
  b.center.z() += n.z_sigma * rng.normal();
  b.yaw = geom::wrap_angle(b.yaw + n.yaw_sigma * rng.normal());
  b.l *= 1.0 + n.size_sigma * rng.normal();
  b.w *= 1.0 + n.size_sigma * rng.normal();
  b.h *= 1.0 + n.size_sigma * rng.normal();
  return b;
}

double kitti_alpha(const geom::Rigid3& lidar_to_camera, const Eigen::Vector3d& center, double yaw) {
  const Eigen::Vector3d heading = lidar_to_camera.R * Eigen::Vector3d(std::cos(yaw), std::sin(yaw), 0.0);
  const double rotation_y = std::atan2(-heading.z(), heading.x());
  const Eigen::Vector3d c = lidar_to_camera * center;
  return geom::wrap_angle(rotation_y - std::atan2(c.x(), c.z()));
}

std::optional<spd::Label> make_label(const SensorBox& box, spd::ObjectClass type,
                                     const spd::Intrinsics& k, const geom::Rigid3& lidar_to_camera,
                                     int width, int height, int occluded, int truncated) {
  spd::Label l;
  l.type = type;
  l.center = box.center;
  l.yaw = box.yaw;
  l.l = box.l;
  l.w = box.w;
  l.h = box.h;
  const auto b2 = label_box_2d(k, lidar_to_camera, l, width, height);
  if (!b2) return std::nullopt;
  l.box2d = *b2;
  l.alpha = kitti_alpha(lidar_to_camera, box.center, box.yaw);
  l.occluded_state = occluded;
  l.truncated_state = truncated;
  return l;
}

}  // namespace covlm::synth
