// Sparse point clouds for the synthetic tree: PCD v0.7, fields x y z intensity, DATA binary.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace covlm::synth {

// Serialises points (x, y, z, intensity 0..255) as a binary PCD file's bytes.
std::string pcd_bytes(const std::vector<Eigen::Vector4f>& points);

// Reads a PCD file's bytes back as (x, y, z, intensity): DATA ascii or binary, any field order,
// every field F 4 with COUNT 1 (intensity 0 when absent). Throws std::runtime_error naming the
// offending header line on anything else (binary_compressed included).
std::vector<Eigen::Vector4f> parse_pcd(const std::string& bytes);

}  // namespace covlm::synth
