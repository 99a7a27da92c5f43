// Loads a V2X-Seq-SPD tree into typed records. It never stops at the first bad file: every
// problem is collected (file, field, what was expected) so `covlm inspect` can list them all.
#pragma once

#include <filesystem>

#include "builder/spd/types.h"

namespace covlm::spd {

struct ReadOptions {
  int threads = 0;              // 0: one per hardware thread
  bool load_labels = true;      // false: data_info and calibration only
  double rotation_tolerance = 1e-3;  // max |R^T R - I| accepted before projecting to SO(3)
};

// Reads root/{vehicle-side,infrastructure-side,cooperative}/data_info.json and every file they
// name. The result is deterministic whatever the thread count.
Dataset read_dataset(const std::filesystem::path& root, const ReadOptions& options = {});

}  // namespace covlm::spd
