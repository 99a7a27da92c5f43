#include "exports/l1_files.h"

#include <cmath>
#include <cstdio>
#include <map>
#include <stdexcept>
#include <string_view>

#include "builder/spd/writer.h"
#include "exports/release_target.h"

namespace covlm::exports {
namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

double fixed(double v, int decimals) {
  const double s = std::pow(10.0, decimals);
  const double r = std::round(v * s) / s;
  return r == 0.0 ? 0.0 : r;  // no "-0.0"
}

namespace {

std::string position_description(const ObjectRecord& o) {
  std::string bin = o.position_bin;
  for (auto& c : bin)
    if (c == '_') c = '-';
  char buf[96];
  std::snprintf(buf, sizeof buf, "%s, %.1f m, bearing %.0f deg", bin.c_str(), o.distance_m, o.bearing_deg);
  return buf;
}

ojson header(const FrameRecord& f, const ojson& provenance) {
  ojson j = ojson::object();
  j["sample_id"] = f.sample_id;
  j["split"] = f.split;
  j["token"] = f.vehicle_frame;
  j["scene_token"] = f.sequence_id;
  j["infrastructure_frame"] = f.infra_frame;
  j["ego_image"] = f.ego_image;
  j["infra_image"] = f.infra_image;
  j["provenance"] = provenance;
  return j;
}

}  // namespace

ojson provenance_from_meta(db::WorkDb& db) {
  const auto meta = db.all_meta();
  auto get = [&](const char* k) {
    auto it = meta.find(k);
    return it == meta.end() ? std::string() : it->second;
  };
  ojson p = ojson::object();
  p["toolkit_version"] = get("toolkit_version");
  p["rules_version"] = get("rules_version");
  p["rules_sha256"] = get("rules_sha256");
  p["split_sha256"] = get("split_sha256");
  p["templates_version"] = get("templates_version");
  p["templates_sha256"] = get("templates_sha256");
  p["model_id"] = "none (rule-computed layer)";
  p["prompt_sha256"] = nullptr;
  return p;
}

ojson l1_perception_json(const FrameRecord& f, const std::vector<ObjectRecord>& objects, const ojson& provenance) {
  ojson j = header(f, provenance);
  j["coordinate_note"] =
      "ego_relative.local_x / local_y are vehicle LiDAR axes (x forward, y left); x_lateral / y_forward "
      "are the waypoint convention (lateral positive to the right, forward positive)";
  ojson arr = ojson::array();
  for (const auto& o : objects) {
    ojson e = ojson::object();
    e["object_index"] = o.object_index;
    e["token"] = o.coop_token;
    e["track_id"] = o.track_id;
    e["category"] = o.category;
    e["category_raw"] = o.category_raw;
    e["visibility_source"] = std::string(public_visibility_source(o.source));
    e["source_view"] = std::string(source_view_name(o.source));
    e["ego_label_token"] = o.ego_label_token.empty() ? ojson() : ojson(o.ego_label_token);
    e["infra_label_token"] = o.infra_label_token.empty() ? ojson() : ojson(o.infra_label_token);
    e["ego_relative"] = {{"local_x", fixed(o.local_x)}, {"local_y", fixed(o.local_y)},
                         {"distance_m", fixed(o.distance_m)}, {"x_lateral", fixed(o.x_lateral)},
                         {"y_forward", fixed(o.y_forward)}, {"bearing_deg", fixed(o.bearing_deg, 2)}};
    e["position_bin"] = o.position_bin;
    e["position_description"] = position_description(o);
    e["speed_mps"] = fixed(o.speed_mps);
    e["yaw_rad"] = fixed(o.yaw_rad, 4);
    e["heading_relative_to_ego"] = std::string(relative_heading_name(o.heading));
    arr.push_back(std::move(e));
  }
  j["objects"] = std::move(arr);
  return j;
}

ojson l1_motion_json(const FrameRecord& f, const std::vector<ObjectRecord>& objects, const ojson& provenance,
                     const SequenceMotionRecord* motion) {
  ojson j = header(f, provenance);
  j["motion_rule"] = motion ? ojson(std::string(motion_rule_name(motion->rule))) : ojson();
  ojson arr = ojson::array();
  for (const auto& o : objects) {
    ojson e = ojson::object();
    e["object_index"] = o.object_index;
    e["track_id"] = o.track_id;
    e["motion_state_refined"] = std::string(motion_state_name(o.motion));
    e["heading_refined"] = std::string(relative_heading_name(o.heading));
    e["smoothed_speed_mps"] = fixed(o.smoothed_speed_mps);
    e["yaw_change_deg"] = fixed(o.yaw_change_deg, 2);
    e["track_frames_in_window"] = o.track_frames_in_window;
    e["window_extent_sec"] = fixed(o.window_extent_sec);
    arr.push_back(std::move(e));
  }
  j["objects_refined"] = std::move(arr);
  return j;
}

L1ExportReport write_l1_files(db::WorkDb& db, const fs::path& out_dir) {
  L1ExportReport rep;
  const ojson prov = provenance_from_meta(db);
  const auto frames = db.frames();
  if (frames.empty()) throw std::runtime_error(db.conn().path() + ": no key frames: run covlm build first");
  std::map<std::string, SequenceMotionRecord> motion;
  for (auto& m : db.sequence_motion()) motion.emplace(m.sequence_id, std::move(m));
  for (const auto& f : frames) {
    const auto objects = db.objects(f.sample_id);
    const auto mit = motion.find(f.sequence_id);
    const SequenceMotionRecord* m = mit == motion.end() ? nullptr : &mit->second;
    for (const char* sub : {"l1_perception", "l1_motion_refined"}) {
      const std::string rel = std::string(sub) + "/" + f.sample_id + ".json";
      if (const std::string why = unsafe_release_path(rel); !why.empty())
        throw std::runtime_error(db.conn().path() + ": frame " + f.sample_id + ": refusing to write " + why);
      const ojson j = std::string_view(sub) == "l1_perception" ? l1_perception_json(f, objects, prov)
                                                               : l1_motion_json(f, objects, prov, m);
      spd::write_text_file(out_dir / rel, j.dump(1) + "\n");
    }
    ++rep.frames;
    rep.files += 2;
  }
  return rep;
}

}  // namespace covlm::exports
