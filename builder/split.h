// The sequence split (rules-v1: by sequence; the official file by default).
#pragma once

#include <filesystem>
#include <string>
#include <unordered_map>

namespace covlm {

struct SequenceSplit {
  std::string path, sha256;
  std::unordered_map<std::string, std::string> split_of;  // sequence id -> train / val / test
  // "" when the sequence is in no section.
  std::string lookup(const std::string& sequence_id) const;
};

// Reads a file with "train", "val" and "test" arrays of 4-digit sequence ids (test_A and any
// other keys are ignored). Throws naming the file and field on bad input or a sequence listed
// in two sections.
SequenceSplit load_split(const std::filesystem::path& path);
std::filesystem::path default_split_path();  // templates_dir()/spd-sequence-split.json

}  // namespace covlm
