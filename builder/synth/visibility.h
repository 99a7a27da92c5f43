// Which objects a camera sees. An object is in view when its whole box is in front of the
// camera, its centre projects inside the image, it lies within the side's labelling range
// (planar distance from the sensor) and its box is at least a few pixels tall. Occlusion is
// measured on a coarse grid over the image (96 x 54 cells whatever the resolution): objects are
// taken near to far by the depth of their centres, each one's silhouette (the convex hull of its
// projected corners) is rasterised at cell centres, and its covered fraction is the share of its
// cells already taken by the silhouettes of nearer objects; more than `max_covered` hidden means
// not visible, as an annotator skips a mostly hidden object. Depth order by centre is exact for
// the non-overlapping boxes of the generator except for long vehicles seen end-on at close range.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "builder/spd/types.h"
#include "builder/synth/render.h"

namespace covlm::synth {

struct WorldBox {
  Eigen::Vector3d center{0, 0, 0};  // geometric centre, world frame
  double l = 0, w = 0, h = 0, yaw = 0;
  bool present = true;  // false: the object does not exist at this time (ignored entirely)
};

struct ViewParams {
  double range = 100.0;            // metres, planar, from `sensor_xy`
  Eigen::Vector2d sensor_xy{0, 0};  // world xy the range is measured from
  double max_covered = 0.7;
  double min_box_height_frac = 1.0 / 120.0;  // of the image height
  int grid_cols = 96, grid_rows = 54;
};

struct ObjectView {
  bool in_view = false;   // front, centre inside, in range, large enough
  bool visible = false;   // in_view and not occluded
  double covered = 0;     // fraction of the clipped 2D box hidden by nearer boxes
  double truncated = 0;   // fraction of the unclipped 2D box outside the image
};

std::vector<ObjectView> compute_visibility(const std::vector<WorldBox>& boxes, const Camera& cam,
                                           const ViewParams& params);

// KITTI-like states from the fractions: occluded 0 (< 0.3 hidden), 1 (< 0.55), 2; truncated
// 0 (< 5 % outside), 1 (< 40 %), 2.
int occluded_state(double covered);
int truncated_state(double truncated);

// The label's 2D box: its 3D box's 8 corners projected through the side's calibration
// (spd::project_box) and clipped to the image. nullopt unless every corner is in front of the
// camera and the projected centre lies inside the image, so the centre is always inside the box.
std::optional<spd::Box2D> label_box_2d(const spd::Intrinsics& k, const geom::Rigid3& lidar_to_camera,
                                       const spd::Label& label, int width, int height);

}  // namespace covlm::synth
