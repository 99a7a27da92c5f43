// Renders one camera view of a synthetic scene: sky, ground, the road of a RoadLayout with its
// markings, and each object as a shaded cuboid drawn far to near, through the camera's K and
// extrinsics, so every label's 2D and 3D box agree with the picture.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "builder/geometry/rigid.h"
#include "builder/spd/types.h"
#include "builder/synth/layout.h"

namespace covlm::synth {

struct RenderObject {
  spd::ObjectClass type = spd::ObjectClass::Car;
  Eigen::Vector3d center_world{0, 0, 0};  // geometric box centre
  double l = 4, w = 1.8, h = 1.5;
  double yaw_world = 0;
  int colour_seed = 0;                    // picks a stable body colour per actor
};

struct Camera {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  geom::Rigid3 world_to_camera;  // OpenCV camera axes: x right, y down, z forward
  int width = 1920, height = 1080;
};

// Camera pose from a position, the world yaw of its viewing direction and a downward pitch
// (radians, positive looks down), without roll; for tests, samples and simple rigs.
geom::Rigid3 world_to_camera_looking(const Eigen::Vector3d& position, double yaw,
                                     double pitch_down);

// Deterministic: the same inputs give the same pixels. `signal_phase` < 0.5 shows red to
// traffic on arms 0 and 2 (green on arms 1 and 3); >= 0.5 swaps them. Thread-safe.
cv::Mat render_view(const RoadLayout& layout, const std::vector<RenderObject>& objects,
                    const Camera& camera, double signal_phase = 0.0);

}  // namespace covlm::synth
