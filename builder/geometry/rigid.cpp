#include "builder/geometry/rigid.h"

#include <Eigen/SVD>
#include <cmath>
#include <numbers>

namespace covlm::geom {

double orthonormality_error(const Eigen::Matrix3d& R) {
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
}

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& R) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d U = svd.matrixU();
  const Eigen::Matrix3d V = svd.matrixV();
  if ((U * V.transpose()).determinant() < 0) U.col(2) *= -1.0;
  return U * V.transpose();
}

Eigen::Matrix3d rot_z(double yaw) {
  return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
}

double yaw_of(const Eigen::Matrix3d& R) { return std::atan2(R(1, 0), R(0, 0)); }

double wrap_angle(double a) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  a = std::fmod(a + std::numbers::pi, kTwoPi);
  if (a <= 0) a += kTwoPi;
  return a - std::numbers::pi;
}

std::array<Eigen::Vector3d, 8> box_corners(const Eigen::Vector3d& c, double l, double w, double h,
                                           double yaw) {
  const Eigen::Matrix3d Rz = rot_z(yaw);
  std::array<Eigen::Vector3d, 8> out;
  int i = 0;
  for (double sx : {0.5, -0.5})
    for (double sy : {0.5, -0.5})
      for (double sz : {0.5, -0.5}) out[static_cast<size_t>(i++)] = c + Rz * Eigen::Vector3d(sx * l, sy * w, sz * h);
  return out;
}

std::optional<Eigen::Vector2d> project_camera_point(const Eigen::Matrix3d& K,
                                                    const Eigen::Vector3d& p_cam,
                                                    double min_depth) {
  if (p_cam.z() < min_depth) return std::nullopt;
  const Eigen::Vector3d uvw = K * p_cam;
  return Eigen::Vector2d(uvw.x() / uvw.z(), uvw.y() / uvw.z());
}

}  // namespace covlm::geom
