// The official label fixes (UniV2X tools/spd_data_converter/update_label_info.json):
// {"vehicle-side": [...], "infrastructure-side": [...], "cooperative": [...]}, each entry
// {"frame": "000872", "token": "...", "operation": []} where [] deletes that token from that
// side's label file of that frame (label/lidar, label/virtuallidar, cooperative/label) and
// [TYPE, TRACK_ID] re-types and re-ids it. Applied by the reader before any stage.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "builder/spd/types.h"

namespace covlm::spd {

enum class FixSide : uint8_t { Vehicle, Infra, Coop };

struct LabelFix {
  FixSide side = FixSide::Vehicle;
  std::string frame, token;
  std::optional<ObjectClass> new_type;  // nullopt: delete the token
  std::string new_track_id;
};

struct LabelFixes {
  std::string file;    // as given
  std::string sha256;  // of the file's bytes, for provenance
  std::vector<LabelFix> fixes;  // file order, sides in the order vehicle, infrastructure, cooperative
  // (side, frame) -> positions in `fixes`
  std::unordered_map<std::string, std::vector<size_t>> by_frame;
  const std::vector<size_t>* of(FixSide side, const std::string& frame) const;
};

// Reads the file; every defect (unreadable, malformed JSON, a bad entry) becomes a Problem
// naming this file and the entry, and the entry is skipped.
LabelFixes load_label_fixes(const std::filesystem::path& file, std::vector<Problem>& problems);

// Applies the fixes of one label file to `labels`; sets applied[i] for each fix i that found
// its token. Deletions first keep the order of the remaining boxes.
template <class L>
void apply_label_fixes(const LabelFixes& fx, FixSide side, const std::string& frame, std::vector<L>& labels,
                       std::vector<char>& applied) {
  const std::vector<size_t>* idx = fx.of(side, frame);
  if (idx == nullptr) return;
  for (size_t i : *idx) {
    const LabelFix& f = fx.fixes[i];
    for (auto it = labels.begin(); it != labels.end(); ++it) {
      if (it->token != f.token) continue;
      if (f.new_type) {
        it->type = *f.new_type;
        it->track_id = f.new_track_id;
      } else {
        labels.erase(it);
      }
      applied[i] = 1;
      break;
    }
  }
}

// The JSON of `fixes` in the UniV2X shape (for tests and the synthetic generator).
std::string label_fixes_json(const std::vector<LabelFix>& fixes);

}  // namespace covlm::spd
