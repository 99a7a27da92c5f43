// Assembles a synthetic V2X-Seq-SPD dataset in memory: the typed records the writer turns into
// JSON, the ground truth, and the images and point clouds still to be rendered. Everything is a
// pure function of the options (no clock, no thread-count dependence), so the same seed gives
// the same bytes.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "builder/spd/types.h"
#include "builder/synth/options.h"
#include "builder/synth/media_jobs.h"
#include "builder/synth/truth.h"

namespace covlm::synth {

struct GeneratedData {
  spd::Dataset dataset;  // root left empty; data_info order = frame id order
  Truth truth;
  std::vector<RenderJob> renders;  // as chosen by SynthOptions::images
  std::vector<CloudJob> clouds;    // every frame of both sides
  std::vector<RoadLayout> maps;    // one per location used, in name order
};

GeneratedData generate_dataset(const SynthOptions& options);

// The sequence ids for `n` sequences from a split file with "train", "val" and "test" arrays:
// train[0], val[0], train[1], val[1], ... then the test ids; the first n, in ascending order.
std::vector<std::string> choose_sequence_ids(const std::filesystem::path& split_file, int n);
// "train", "val" or "test" for a sequence id of that split file ("" if absent).
std::string split_of(const std::filesystem::path& split_file, const std::string& sequence_id);

std::filesystem::path default_split_file();

}  // namespace covlm::synth
