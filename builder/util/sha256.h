// SHA-256 for provenance hashes (rules, templates, prompts, images, manifests).
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

namespace covlm {

std::string sha256_hex(std::string_view data);

// The hash of bytes given in pieces (a file as it is written, without reading it back).
class Sha256Stream {
 public:
  Sha256Stream();
  ~Sha256Stream();
  Sha256Stream(const Sha256Stream&) = delete;
  Sha256Stream& operator=(const Sha256Stream&) = delete;
  void update(std::string_view data);
  std::string hex();  // once, after the last update

 private:
  void* ctx_;  // EVP_MD_CTX
};
// Throws std::runtime_error naming the file when it cannot be read.
std::string sha256_file_hex(const std::filesystem::path& path);

// The whole file as bytes; throws std::runtime_error naming the file.
std::string read_file_bytes(const std::filesystem::path& path);

}  // namespace covlm
