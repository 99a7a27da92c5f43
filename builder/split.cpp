#include "builder/split.h"

#include <nlohmann/json.hpp>
#include <stdexcept>

#include "builder/paths.h"
#include "builder/util/sha256.h"

namespace covlm {

std::string SequenceSplit::lookup(const std::string& sequence_id) const {
  auto it = split_of.find(sequence_id);
  return it == split_of.end() ? std::string() : it->second;
}

std::filesystem::path default_split_path() { return templates_dir() / "spd-sequence-split.json"; }

SequenceSplit load_split(const std::filesystem::path& path) {
  SequenceSplit out;
  out.path = path.string();
  const std::string bytes = read_file_bytes(path);
  out.sha256 = sha256_hex(bytes);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(bytes);
  } catch (const nlohmann::json::parse_error& e) {
    throw std::runtime_error(out.path + ": malformed JSON: " + e.what());
  }
  // The public split file nests the sequence split under batch_split; accept both shapes.
  if (j.contains("batch_split")) j = j["batch_split"];
  for (const char* section : {"train", "val", "test"}) {
    if (!j.contains(section) || !j[section].is_array())
      throw std::runtime_error(out.path + ": field '" + section + "': expected an array of sequence ids");
    for (const auto& id : j[section]) {
      if (!id.is_string())
        throw std::runtime_error(out.path + ": field '" + section + "': expected strings such as \"0003\"");
      const std::string s = id.get<std::string>();
      auto [it, inserted] = out.split_of.emplace(s, section);
      if (!inserted)
        throw std::runtime_error(out.path + ": field '" + section + "': sequence " + s +
                                 " is already in '" + it->second + "'");
    }
  }
  return out;
}

}  // namespace covlm
