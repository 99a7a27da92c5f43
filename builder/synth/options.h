// What `covlm synth` (and the C++ API behind it) can be asked for. Only the fields that change
// the output are recorded in the manifest: threads and force never do.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/synth/ego_script.h"

namespace covlm::synth {

enum class ImageMode { All, KeyFrames, None };
enum class NoiseMode { Default, Off };
std::string_view image_mode_name(ImageMode m);  // "all", "keyframes", "none"
std::optional<ImageMode> parse_image_mode(std::string_view s);
std::string_view noise_mode_name(NoiseMode m);  // "default", "off"
std::optional<NoiseMode> parse_noise_mode(std::string_view s);
// Synthetic: the format spec's tidy shapes. Real: also every convention of the authors' own
// files (docs/synthetic-data.md, "Real conventions"), so tests read real-shaped trees.
enum class Conventions { Synthetic, Real };
std::string_view conventions_name(Conventions c);  // "synthetic", "real"
std::optional<Conventions> parse_conventions(std::string_view s);

struct SynthOptions {
  uint64_t seed = 1;
  int sequences = 4;
  int frames = 180;                      // vehicle frames per sequence (10 Hz)
  std::vector<int> frames_per_sequence;  // entry k > 0 overrides `frames` for sequence k
  int width = 1920, height = 1080;
  ImageMode images = ImageMode::All;
  NoiseMode noise = NoiseMode::Default;
  int threads = 0;  // 0: one per hardware thread; never changes the output
  // Auto cycles lane change, stop-and-go, left turn, right turn over the sequences; any other
  // value forces that script on every sequence (Straight at `ego_speed` m/s).
  EgoScriptKind ego_script = EgoScriptKind::Auto;
  double ego_speed = 10.0;
  // Actors per sequence, drawn with density rising linearly towards the maximum.
  int actors_min = 30, actors_max = 60;
  // Drop every actor that would be seen only from the roadside in some paired frame, so no frame
  // has a roadside-only object.
  bool no_roadside_only = false;
  // Add one pedestrian per sequence that exists only around one key frame (just ahead of the
  // ego), so its cooperative track has a single observation.
  bool single_frame_actor = false;
  Conventions conventions = Conventions::Synthetic;
  bool force = false;  // generate_tree: replace an existing output folder (after success)
  // The sequence split (templates/spd-sequence-split.json shape); empty: the official one.
  std::filesystem::path split_file;
};

int frames_of(const SynthOptions& o, int sequence_index);
// Throws std::invalid_argument naming the first bad field.
void validate(const SynthOptions& o);
// The output-relevant options, for the manifest.
nlohmann::ordered_json options_to_json(const SynthOptions& o);

}  // namespace covlm::synth
