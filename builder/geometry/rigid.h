// Rigid transforms and the small amount of geometry every layer shares.
// Convention (as in the SPD tools): T_a_to_b maps points in frame a to frame b, p_b = R p_a + t.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <optional>

namespace covlm::geom {

struct Rigid3 {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return R * p + t; }
  // (a * b) applies b first, then a.
  Rigid3 operator*(const Rigid3& b) const { return {R * b.R, R * b.t + t}; }
  // Exact for orthonormal R, which the reader guarantees by projecting every loaded rotation.
  Rigid3 inverse() const { return {R.transpose(), -(R.transpose() * t)}; }
};

// p_b = A p_a + t with a general invertible A: the roadside virtuallidar_to_camera, which in the
// release is the authors' combined projection (det about 0.83), not a rotation. Only the
// transforms that chain poses are rigid.
struct Affine3 {
  Eigen::Matrix3d A = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  Affine3() = default;
  Affine3(const Eigen::Matrix3d& a, const Eigen::Vector3d& tr) : A(a), t(tr) {}
  Affine3(const Rigid3& r) : A(r.R), t(r.t) {}  // NOLINT: every rigid transform is one

  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return A * p + t; }
  // (a * b) applies b first, then a.
  Affine3 operator*(const Affine3& b) const { return {A * b.A, A * b.t + t}; }
  // The general inverse (LU); the caller has checked that A is not singular.
  Affine3 inverse() const {
    const Eigen::Matrix3d inv = A.inverse();
    return {inv, -(inv * t)};
  }
};

// Largest absolute entry of R^T R - I: the reader's orthonormality measure.
double orthonormality_error(const Eigen::Matrix3d& R);
// The nearest rotation (polar decomposition through the SVD), with det +1.
Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& R);

Eigen::Matrix3d rot_z(double yaw);
// Yaw of the rotated x axis about +z, counter-clockwise from +x.
double yaw_of(const Eigen::Matrix3d& R);
// Into (-pi, pi].
double wrap_angle(double a);

// The 8 corners of a box with centre c, length l along the heading, width w, height h.
std::array<Eigen::Vector3d, 8> box_corners(const Eigen::Vector3d& c, double l, double w, double h,
                                           double yaw);

// Pixel of a point given in the camera frame (OpenCV axes: x right, y down, z forward);
// nullopt when the point is not in front of the camera.
std::optional<Eigen::Vector2d> project_camera_point(const Eigen::Matrix3d& K,
                                                    const Eigen::Vector3d& p_cam,
                                                    double min_depth = 0.1);

}  // namespace covlm::geom
