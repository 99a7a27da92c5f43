// Loads a V2X-Seq-SPD tree into typed records. It never stops at the first bad file: every
// problem is collected (file, field, what was expected) so `covlm inspect` can list them all.
#pragma once

#include <filesystem>

#include "builder/spd/types.h"

namespace covlm::spd {

// The reader's tolerances and inputs, shared by `covlm inspect` and `covlm build` (the same
// command-line options fill it in both: cli/options.h add_read_options).
struct ReadOptions {
  int threads = 0;              // 0: one per hardware thread
  bool load_labels = true;      // false: data_info and calibration only
  double rotation_tolerance = 1e-3;  // max |R^T R - I| accepted before projecting to SO(3)
  bool check_media = true;      // stat image_path/pointcloud_path to fill *_present
  // The official label fixes (UniV2X update_label_info.json) applied to the label files as
  // they are read; empty: none. Dataset::label_fixes reports what they did.
  std::filesystem::path label_fixes;
};

// Reads root/{vehicle-side,infrastructure-side,cooperative}/data_info.json and every file they
// name. The result is deterministic whatever the thread count. Never throws on bad input (only
// on std::bad_alloc): every problem is in Dataset::problems, in this order: the vehicle,
// infrastructure and cooperative data_info.json (records, duplicates, cross-references), then
// each vehicle frame's files, each infrastructure frame's, each pair's label file, in
// data_info order. Accepted variants and problem kinds: docs/spd-reader.md.
Dataset read_dataset(const std::filesystem::path& root, const ReadOptions& options = {});

}  // namespace covlm::spd
