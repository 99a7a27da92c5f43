#include "builder/synth/cloud.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include "builder/geometry/rigid.h"

namespace covlm::synth {

std::vector<Eigen::Vector4f> sample_cloud(const std::vector<SensorBox>& boxes, double ground_z, Rng& rng) {
  std::vector<Eigen::Vector4f> pts;
  constexpr int kGround = 160;
  for (int i = 0; i < kGround; ++i) {
    // Uniform over an annulus of 3..60 m, denser near the sensor like a real scan.
    const double r = 3.0 + 57.0 * rng.uniform() * rng.uniform();
    const double a = rng.uniform(-std::numbers::pi, std::numbers::pi);
    pts.emplace_back(static_cast<float>(r * std::cos(a)), static_cast<float>(r * std::sin(a)),
                     static_cast<float>(ground_z + rng.normal(0.0, 0.02)), static_cast<float>(rng.uniform(8.0, 40.0)));
  }
  for (const auto& b : boxes) {
    const double dist = std::max(2.0, b.center.head<2>().norm());
    const int n = std::clamp(static_cast<int>(600.0 / dist), 6, 60);
    const Eigen::Matrix3d R = geom::rot_z(b.yaw);
    // Faces as (normal axis, sign); a face is sampled if it faces the sensor at the origin.
    std::array<Eigen::Vector3d, 6> normals = {Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitX(),
                                              Eigen::Vector3d::UnitY(), -Eigen::Vector3d::UnitY(),
                                              Eigen::Vector3d::UnitZ(), -Eigen::Vector3d::UnitZ()};
    const Eigen::Vector3d half(b.l / 2, b.w / 2, b.h / 2);
    std::vector<int> facing;
    for (int f = 0; f < 6; ++f) {
      const Eigen::Vector3d n_local = normals[static_cast<size_t>(f)];
      const Eigen::Vector3d centre = b.center + R * n_local.cwiseProduct(half);
      if ((R * n_local).dot(-centre) > 0) facing.push_back(f);
    }
    if (facing.empty()) continue;
    const float intensity = static_cast<float>(rng.uniform(60.0, 220.0));
    for (int i = 0; i < n; ++i) {
      const int f = facing[static_cast<size_t>(rng.uniform_int(0, static_cast<int>(facing.size()) - 1))];
      Eigen::Vector3d local(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
      const int axis = f / 2;
      local[axis] = (f % 2 == 0) ? 1.0 : -1.0;
      const Eigen::Vector3d p = b.center + R * local.cwiseProduct(half);
      pts.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), intensity);
    }
  }
  return pts;
}

}  // namespace covlm::synth
