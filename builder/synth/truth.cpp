#include "builder/synth/truth.h"

#include <fstream>
#include <sstream>
#include <stdexcept>

#include "builder/spd/writer.h"

namespace covlm::synth {
namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

ojson ego_to_json(const TruthEgo& e) {
  ojson j = ojson::object();
  j["sequence_id"] = e.sequence_id;
  j["vehicle_frame"] = e.vehicle_frame;
  j["infra_frame"] = e.infra_frame.empty() ? ojson(nullptr) : ojson(e.infra_frame);
  j["timestamp"] = e.timestamp;
  j["image_timestamp"] = e.image_timestamp;
  j["x"] = e.x;
  j["y"] = e.y;
  j["yaw"] = e.yaw;
  j["speed"] = e.speed;
  j["maneuver"] = e.maneuver;
  j["qa"] = std::string(1, e.qa);
  j["segment"] = e.segment;
  j["clean"] = e.clean;
  j["key_frame"] = e.key_frame;
  return j;
}

ojson object_to_json(const TruthObject& o) {
  ojson j = ojson::object();
  j["vehicle_frame"] = o.vehicle_frame;
  j["sequence_id"] = o.sequence_id;
  j["track_id"] = o.track_id;
  j["token"] = o.token.empty() ? ojson(nullptr) : ojson(o.token);
  j["veh_track_id"] = o.veh_track_id;
  j["inf_track_id"] = o.inf_track_id;
  j["class"] = std::string(spd::class_name(o.type));
  j["visible_ego"] = o.visible_ego;
  j["visible_infra"] = o.visible_infra;
  j["labelled"] = o.labelled;
  j["x"] = o.position.x();
  j["y"] = o.position.y();
  j["z"] = o.position.z();
  j["yaw"] = o.yaw;
  j["speed"] = o.speed;
  j["role"] = o.role;
  j["behaviour"] = o.behaviour;
  j["behaviour_stable"] = o.behaviour_stable;
  j["near_track_end"] = o.near_track_end;
  j["track_max_displacement"] = o.track_max_displacement;
  return j;
}

namespace {

// Streams one JSON line per row, so a full-scale truth never sits in memory as one string.
template <typename Rows, typename ToJson>
void write_jsonl(const fs::path& p, const Rows& rows, ToJson&& to_json) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(p.string() + ": cannot open for writing");
  for (const auto& r : rows) out << to_json(r).dump() << '\n';
  out.close();
  if (!out) throw std::runtime_error(p.string() + ": write failed");
}

}  // namespace

void write_truth(const Truth& truth, const fs::path& dir) {
  spd::write_text_file(dir / "manifest.json", truth.manifest.dump(2) + "\n");
  write_jsonl(dir / "ego.jsonl", truth.ego, ego_to_json);
  write_jsonl(dir / "objects.jsonl", truth.objects, object_to_json);
}

namespace {

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw std::runtime_error(p.string() + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

template <typename F>
void for_each_line(const fs::path& p, F&& f) {
  std::istringstream in(read_file(p));
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty()) continue;
    try {
      f(nlohmann::json::parse(line));
    } catch (const std::exception& e) {
      throw std::runtime_error(p.string() + ":" + std::to_string(n) + ": " + e.what());
    }
  }
}

std::string opt_string(const nlohmann::json& j, const char* key) {
  const auto& v = j.at(key);
  return v.is_null() ? std::string() : v.get<std::string>();
}

}  // namespace

Truth load_truth(const fs::path& dir) {
  Truth t;
  try {
    t.manifest = ojson::parse(read_file(dir / "manifest.json"));
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error((dir / "manifest.json").string() + ": " + e.what());
  }
  for_each_line(dir / "ego.jsonl", [&](const nlohmann::json& j) {
    TruthEgo e;
    e.sequence_id = j.at("sequence_id").get<std::string>();
    e.vehicle_frame = j.at("vehicle_frame").get<std::string>();
    e.infra_frame = opt_string(j, "infra_frame");
    e.timestamp = j.at("timestamp").get<int64_t>();
    e.image_timestamp = j.at("image_timestamp").get<int64_t>();
    e.x = j.at("x").get<double>();
    e.y = j.at("y").get<double>();
    e.yaw = j.at("yaw").get<double>();
    e.speed = j.at("speed").get<double>();
    e.maneuver = j.at("maneuver").get<std::string>();
    const std::string qa = j.at("qa").get<std::string>();
    if (qa.size() != 1) throw std::runtime_error("qa must be one letter");
    e.qa = qa[0];
    e.segment = j.at("segment").get<int>();
    e.clean = j.at("clean").get<bool>();
    e.key_frame = j.at("key_frame").get<bool>();
    t.ego.push_back(std::move(e));
  });
  for_each_line(dir / "objects.jsonl", [&](const nlohmann::json& j) {
    TruthObject o;
    o.vehicle_frame = j.at("vehicle_frame").get<std::string>();
    o.sequence_id = j.at("sequence_id").get<std::string>();
    o.track_id = j.at("track_id").get<std::string>();
    o.token = opt_string(j, "token");
    o.veh_track_id = j.at("veh_track_id").get<std::string>();
    o.inf_track_id = j.at("inf_track_id").get<std::string>();
    const auto type = spd::parse_class(j.at("class").get<std::string>());
    if (!type) throw std::runtime_error("unknown class");
    o.type = *type;
    o.visible_ego = j.at("visible_ego").get<bool>();
    o.visible_infra = j.at("visible_infra").get<bool>();
    o.labelled = j.at("labelled").get<bool>();
    o.position = {j.at("x").get<double>(), j.at("y").get<double>(), j.at("z").get<double>()};
    o.yaw = j.at("yaw").get<double>();
    o.speed = j.at("speed").get<double>();
    o.role = j.at("role").get<std::string>();
    o.behaviour = j.at("behaviour").get<std::string>();
    o.behaviour_stable = j.at("behaviour_stable").get<bool>();
    o.near_track_end = j.at("near_track_end").get<bool>();
    o.track_max_displacement = j.at("track_max_displacement").get<double>();
    t.objects.push_back(std::move(o));
  });
  return t;
}

}  // namespace covlm::synth
