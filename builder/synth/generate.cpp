#include "builder/synth/generate.h"

#include <algorithm>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include "builder/paths.h"
#include "builder/synth/scene.h"
#include "builder/synth/sequence_records.h"
#include "builder/synth/truth_build.h"

namespace covlm::synth {
namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

namespace {

// The tree-wide stream (gaps between sequences, track-id skips), apart from every sequence's.
constexpr uint64_t kGlobalStream = 0xfffffff1ULL;

nlohmann::json read_json_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw std::runtime_error(p.string() + ": cannot open the split file");
  std::ostringstream ss;
  ss << in.rdbuf();
  try {
    return nlohmann::json::parse(ss.str());
  } catch (const std::exception& e) {
    throw std::runtime_error(p.string() + ": " + e.what());
  }
}

std::vector<std::string> ids_of(const nlohmann::json& j, const char* key, const fs::path& p) {
  if (!j.contains(key) || !j.at(key).is_array())
    throw std::runtime_error(p.string() + ": no \"" + key + "\" array");
  return j.at(key).get<std::vector<std::string>>();
}

// Drops actors seen only from the roadside in some paired frame until none is left.
bool drop_roadside_only(SequenceScene& s, const SequenceRecords& r) {
  std::vector<char> drop(s.actors.size(), 0);
  for (size_t i = 0; i < s.timeline.vehicle.size(); ++i) {
    const int j = s.timeline.pair_of_vehicle[i];
    if (j < 0) continue;
    for (size_t a = 0; a < s.actors.size(); ++a)
      if (!r.veh_seen[i][a] && r.inf_seen[static_cast<size_t>(j)][a]) drop[a] = 1;
  }
  std::vector<SceneActor> kept;
  int single = -1;
  for (size_t a = 0; a < s.actors.size(); ++a) {
    if (drop[a]) continue;
    if (static_cast<int>(a) == s.single_frame_actor) single = static_cast<int>(kept.size());
    kept.push_back(std::move(s.actors[a]));
  }
  const bool changed = kept.size() != s.actors.size();
  s.actors = std::move(kept);
  s.single_frame_actor = single;
  if (single < 0) s.single_frame_vehicle_frame.clear();
  return changed;
}

void index_dataset(spd::Dataset& ds) {
  for (size_t i = 0; i < ds.vehicle.size(); ++i) ds.vehicle_index[ds.vehicle[i].frame_id] = i;
  for (size_t i = 0; i < ds.infra.size(); ++i) ds.infra_index[ds.infra[i].frame_id] = i;
  for (size_t i = 0; i < ds.coop.size(); ++i) ds.coop_index[ds.coop[i].vehicle_frame] = i;
}

}  // namespace

fs::path default_split_file() { return templates_dir() / "spd-sequence-split.json"; }

std::vector<std::string> choose_sequence_ids(const fs::path& split_file, int n) {
  const nlohmann::json j = read_json_file(split_file);
  const auto train = ids_of(j, "train", split_file);
  const auto val = ids_of(j, "val", split_file);
  const auto test = ids_of(j, "test", split_file);
  std::vector<std::string> order;
  for (size_t i = 0; i < std::max(train.size(), val.size()); ++i) {
    if (i < train.size()) order.push_back(train[i]);
    if (i < val.size()) order.push_back(val[i]);
  }
  order.insert(order.end(), test.begin(), test.end());
  if (n > static_cast<int>(order.size()))
    throw std::runtime_error(split_file.string() + ": has only " + std::to_string(order.size()) + " sequences");
  order.resize(static_cast<size_t>(n));
  std::sort(order.begin(), order.end());
  return order;
}

std::string split_of(const fs::path& split_file, const std::string& id) {
  const nlohmann::json j = read_json_file(split_file);
  for (const char* key : {"train", "val", "test"})
    for (const auto& s : ids_of(j, key, split_file))
      if (s == id) return key;
  return "";
}

GeneratedData generate_dataset(const SynthOptions& o) {
  validate(o);
  const fs::path split_file = o.split_file.empty() ? default_split_file() : o.split_file;
  const auto ids = choose_sequence_ids(split_file, o.sequences);
  const LabelNoise noise = o.noise == NoiseMode::Default ? default_label_noise() : LabelNoise{};

  GeneratedData g;
  Rng global(seed_of({o.seed, kGlobalStream}));
  SceneCounters counters;
  counters.coop_track = 1000 + global.uniform_int(0, 800);
  counters.veh_track = 9000 + global.uniform_int(0, 800);
  counters.inf_track = 30000 + global.uniform_int(0, 800);
  std::set<std::string> maps_used;
  ojson seq_manifest = ojson::array();
  size_t n_coop_labels = 0, n_veh_labels = 0, n_inf_labels = 0, n_actors = 0;
  std::map<std::string, size_t> from_side;

  for (int k = 0; k < o.sequences; ++k) {
    const std::string& id = ids[static_cast<size_t>(k)];
    SequenceScene s = make_scene(o, k, id, split_of(split_file, id), counters, global);
    SequenceRecords r = make_sequence_records(s, noise, o.seed);
    // Removing an occluder can expose another actor to the roadside alone, hence the loop.
    while (o.no_roadside_only && drop_roadside_only(s, r)) r = make_sequence_records(s, noise, o.seed);

    add_sequence_truth(s, r, g.truth);
    add_media_jobs(o, s, r, g.renders, g.clouds);
    seq_manifest.push_back(sequence_manifest(s, r));
    maps_used.insert(s.location->layout.name);
    n_actors += s.actors.size();
    for (const auto& v : r.vehicle) n_veh_labels += v.labels_lidar.size();
    for (const auto& v : r.infra) n_inf_labels += v.labels_virtuallidar.size();
    for (const auto& p : r.coop) {
      n_coop_labels += p.labels.size();
      for (const auto& l : p.labels) from_side[std::string(spd::from_side_name(l.from_side))]++;
    }
    for (auto& v : r.vehicle) g.dataset.vehicle.push_back(std::move(v));
    for (auto& v : r.infra) g.dataset.infra.push_back(std::move(v));
    for (auto& p : r.coop) g.dataset.coop.push_back(std::move(p));
  }
  index_dataset(g.dataset);
  for (const auto& name : maps_used) {
    for (const auto& loc : locations())
      if (loc.layout.name == name) g.maps.push_back(loc.layout);
    g.dataset.maps.push_back(name);
  }

  size_t key_frames = 0;
  for (const auto& e : g.truth.ego) key_frames += e.key_frame ? 1 : 0;
  ojson& m = g.truth.manifest;
  m["generator"] = "covlm synth";
  m["generator_version"] = kGeneratorVersion;
  m["seed"] = o.seed;
  m["options"] = options_to_json(o);
  m["noise"] = {{"enabled", o.noise == NoiseMode::Default},
                {"label_position_sigma_m", noise.position_sigma},
                {"label_z_sigma_m", noise.z_sigma},
                {"label_yaw_sigma_rad", noise.yaw_sigma},
                {"label_size_sigma_rel", noise.size_sigma},
                {"calibration_bias_translation_m", {0.5, 1.5}},
                {"calibration_bias_yaw_deg", o.noise == NoiseMode::Default ? ojson({0.05, 0.15}) : ojson({0.0, 0.0})}};
  m["ranges_m"] = {{"ego", kEgoRange}, {"infra", kInfraRange}};
  const double both = static_cast<double>(from_side["coop"]), inf = static_cast<double>(from_side["inf"]);
  m["counts"] = {{"sequences", o.sequences},
                 {"vehicle_frames", g.dataset.vehicle.size()},
                 {"infra_frames", g.dataset.infra.size()},
                 {"pairs", g.dataset.coop.size()},
                 {"key_frames", key_frames},
                 {"actors", n_actors},
                 {"vehicle_labels", n_veh_labels},
                 {"infra_labels", n_inf_labels},
                 {"coop_labels", n_coop_labels},
                 {"coop_from_side", from_side},
                 {"coop_labels_per_pair", g.dataset.coop.empty() ? 0.0 : static_cast<double>(n_coop_labels) / static_cast<double>(g.dataset.coop.size())},
                 {"roadside_only_share", n_coop_labels == 0 ? 0.0 : inf / static_cast<double>(n_coop_labels)},
                 {"both_share", n_coop_labels == 0 ? 0.0 : both / static_cast<double>(n_coop_labels)},
                 {"images", g.renders.size()},
                 {"point_clouds", g.clouds.size()}};
  m["sequences"] = seq_manifest;
  return g;
}

}  // namespace covlm::synth
