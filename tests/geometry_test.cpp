#include <gtest/gtest.h>

#include <numbers>

#include "builder/geometry/rigid.h"
#include "builder/keyframes.h"

namespace covlm::geom {
namespace {

TEST(Rigid3, InverseUndoesTransform) {
  Rigid3 T{rot_z(0.7), {3.0, -2.0, 1.0}};
  const Eigen::Vector3d p(10, 5, -1);
  EXPECT_NEAR(((T.inverse() * T) * p - p).norm(), 0.0, 1e-12);
  EXPECT_NEAR((T * p - (T.R * p + T.t)).norm(), 0.0, 1e-12);
}

TEST(Rigid3, WrapAngleStaysInHalfOpenInterval) {
  EXPECT_NEAR(wrap_angle(3 * std::numbers::pi), std::numbers::pi, 1e-12);
  EXPECT_NEAR(wrap_angle(-std::numbers::pi), std::numbers::pi, 1e-12);
  EXPECT_NEAR(wrap_angle(0.25), 0.25, 1e-12);
  EXPECT_NEAR(wrap_angle(-7.0), -7.0 + 2 * std::numbers::pi, 1e-12);
}

TEST(Rigid3, NearestRotationRepairsSmallDrift) {
  Eigen::Matrix3d R = rot_z(0.3);
  R(0, 1) += 1e-4;
  EXPECT_GT(orthonormality_error(R), 1e-5);
  EXPECT_LT(orthonormality_error(nearest_rotation(R)), 1e-12);
  EXPECT_NEAR(yaw_of(nearest_rotation(R)), 0.3, 1e-3);
}

TEST(KeyFrames, FirstCooperativeFrameInEachWindowOfFive) {
  // Window starts at 000010: [10..14] keeps 10, [15..19] keeps 16 (15 missing), [20..24] keeps 23.
  auto kept = covlm::select_key_frames({"000023", "000010", "000011", "000016", "000019", "000024"});
  EXPECT_EQ(kept, (std::vector<std::string>{"000010", "000016", "000023"}));
  EXPECT_TRUE(covlm::select_key_frames({}).empty());
}

}  // namespace
}  // namespace covlm::geom
