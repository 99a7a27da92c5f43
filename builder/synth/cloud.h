// Sparse point clouds for the PCD files: a few hundred points on the ground around the sensor
// and on the sensor-facing faces of the boxes that side labels, in the sensor's own frame.
// They exist so the tree is complete and loaders have something to read, not for perception.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "builder/synth/labels.h"
#include "builder/util/rng.h"

namespace covlm::synth {

// `ground_z`: the ground plane's z in the sensor frame. Intensities are 0..255.
std::vector<Eigen::Vector4f> sample_cloud(const std::vector<SensorBox>& boxes, double ground_z, Rng& rng);

}  // namespace covlm::synth
