#include "builder/synth/options.h"

#include <stdexcept>
#include <string>

namespace covlm::synth {

std::string_view image_mode_name(ImageMode m) {
  switch (m) {
    case ImageMode::All: return "all";
    case ImageMode::KeyFrames: return "keyframes";
    case ImageMode::None: return "none";
  }
  return "all";
}

std::optional<ImageMode> parse_image_mode(std::string_view s) {
  if (s == "all") return ImageMode::All;
  if (s == "keyframes") return ImageMode::KeyFrames;
  if (s == "none") return ImageMode::None;
  return std::nullopt;
}

std::string_view noise_mode_name(NoiseMode m) { return m == NoiseMode::Off ? "off" : "default"; }

std::optional<NoiseMode> parse_noise_mode(std::string_view s) {
  if (s == "default") return NoiseMode::Default;
  if (s == "off") return NoiseMode::Off;
  return std::nullopt;
}

std::string_view conventions_name(Conventions c) { return c == Conventions::Real ? "real" : "synthetic"; }

std::optional<Conventions> parse_conventions(std::string_view s) {
  if (s == "synthetic") return Conventions::Synthetic;
  if (s == "real") return Conventions::Real;
  return std::nullopt;
}

int frames_of(const SynthOptions& o, int k) {
  const size_t i = static_cast<size_t>(k);
  if (k >= 0 && i < o.frames_per_sequence.size() && o.frames_per_sequence[i] > 0)
    return o.frames_per_sequence[i];
  return o.frames;
}

void validate(const SynthOptions& o) {
  const auto bad = [](const std::string& what) { throw std::invalid_argument(what); };
  if (o.sequences < 1 || o.sequences > 95) bad("sequences must be in 1..95 (the official split has 95)");
  for (int k = 0; k < o.sequences; ++k)
    if (frames_of(o, k) < 10 || frames_of(o, k) > 3000) bad("frames per sequence must be in 10..3000");
  if (o.width < 64 || o.height < 36 || o.width > 8192 || o.height > 8192)
    bad("image size must be within 64x36 .. 8192x8192");
  if (o.threads < 0) bad("threads must be >= 0");
  if (o.actors_min < 0 || o.actors_max < o.actors_min || o.actors_max > 500)
    bad("actor counts must satisfy 0 <= min <= max <= 500");
  if (o.ego_speed < 0 || o.ego_speed > 25) bad("ego speed must be in 0..25 m/s");
}

nlohmann::ordered_json options_to_json(const SynthOptions& o) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  j["seed"] = o.seed;
  j["sequences"] = o.sequences;
  j["frames"] = o.frames;
  j["frames_per_sequence"] = o.frames_per_sequence;
  j["width"] = o.width;
  j["height"] = o.height;
  j["images"] = std::string(image_mode_name(o.images));
  j["noise"] = std::string(noise_mode_name(o.noise));
  j["ego_script"] = std::string(ego_script_name(o.ego_script));
  j["ego_speed"] = o.ego_speed;
  j["actors_min"] = o.actors_min;
  j["actors_max"] = o.actors_max;
  j["no_roadside_only"] = o.no_roadside_only;
  j["single_frame_actor"] = o.single_frame_actor;
  // Only when not the default, so the manifests of existing trees keep their bytes.
  if (o.conventions != Conventions::Synthetic) j["conventions"] = std::string(conventions_name(o.conventions));
  j["split_file"] = o.split_file.empty() ? std::string("official") : o.split_file.filename().string();
  return j;
}

}  // namespace covlm::synth
