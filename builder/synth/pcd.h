// Sparse point clouds for the synthetic tree: PCD v0.7, fields x y z intensity, DATA binary.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace covlm::synth {

// Serialises points (x, y, z, intensity 0..255) as a binary PCD file's bytes.
std::string pcd_bytes(const std::vector<Eigen::Vector4f>& points);

}  // namespace covlm::synth
