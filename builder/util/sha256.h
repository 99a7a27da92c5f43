// SHA-256 for provenance hashes (rules, templates, prompts, images, manifests).
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

namespace covlm {

std::string sha256_hex(std::string_view data);
// Throws std::runtime_error naming the file when it cannot be read.
std::string sha256_file_hex(const std::filesystem::path& path);

// The whole file as bytes; throws std::runtime_error naming the file.
std::string read_file_bytes(const std::filesystem::path& path);

}  // namespace covlm
