// Writes a synthetic tree to disk: OUT/V2X-Seq-SPD/ (the dataset) and OUT/ground-truth/ (never
// inside the dataset). Everything goes into a staging folder beside OUT that is renamed into
// place only after the last file is written, so a failed or killed run never leaves a
// half-written OUT; an existing OUT is refused unless `force`, and then replaced only on success.
#pragma once

#include <cstddef>
#include <filesystem>

#include "builder/synth/options.h"

namespace covlm::synth {

struct TreeSummary {
  int sequences = 0;
  size_t vehicle_frames = 0, infra_frames = 0, pairs = 0;
  size_t actors = 0, coop_labels = 0, images = 0, point_clouds = 0;
  double roadside_only_share = 0;
};

TreeSummary generate_tree(const SynthOptions& options, const std::filesystem::path& out);

// The staging folder generate_tree uses for `out` in this process.
std::filesystem::path staging_path(const std::filesystem::path& out);

}  // namespace covlm::synth
