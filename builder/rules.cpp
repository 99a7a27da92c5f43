#include "builder/rules.h"

#include <nlohmann/json.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <set>
#include <stdexcept>

#include "builder/paths.h"
#include "builder/spd/types.h"
#include "builder/util/sha256.h"

namespace covlm {
namespace {

using json = nlohmann::json;

// Reads fields and remembers which it read: a field nobody reads is unknown to the file's
// version and refused (a typo would otherwise leave a threshold at its compiled default).
struct Reader {
  std::string file;
  mutable std::set<std::string> read;
  std::string version_name;  // the file's version, once known

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw RulesError(file + ": field '" + field + "': " + what);
  }
  const json& at(const json& obj, const std::string& parent, const char* key) const {
    const std::string field = parent.empty() ? key : parent + "." + key;
    if (!obj.is_object()) fail(parent, "expected an object");
    auto it = obj.find(key);
    if (it == obj.end()) fail(field, "missing (every rule is required)");
    read.insert(field);
    return *it;
  }
  double number(const json& obj, const std::string& parent, const char* key) const {
    const json& v = at(obj, parent, key);
    if (!v.is_number()) fail(parent + "." + key, "expected a number, found " + std::string(v.type_name()));
    const double d = v.get<double>();
    if (!std::isfinite(d)) fail(parent + "." + key, "expected a finite number");
    return d;
  }
  // A threshold with its range: lo <= value <= hi.
  double number_in(const json& obj, const std::string& parent, const char* key, double lo, double hi) const {
    const double d = number(obj, parent, key);
    if (d < lo || d > hi) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "expected %g to %g, found %g", lo, hi, d);
      fail(parent + "." + key, buf);
    }
    return d;
  }
  double positive(const json& obj, const std::string& parent, const char* key) const {
    const double d = number(obj, parent, key);
    if (!(d > 0)) fail(parent + "." + key, "expected a positive number, found " + json(d).dump());
    return d;
  }
  int integer(const json& obj, const std::string& parent, const char* key) const {
    const json& v = at(obj, parent, key);
    if (!v.is_number_integer()) fail(parent + "." + key, "expected an integer");
    if (v.get<int64_t>() < INT32_MIN || v.get<int64_t>() > INT32_MAX) fail(parent + "." + key, "expected a 32-bit integer");
    return v.get<int>();
  }
  int64_t integer64(const json& obj, const std::string& parent, const char* key) const {
    const json& v = at(obj, parent, key);
    if (!v.is_number_integer()) fail(parent + "." + key, "expected an integer");
    return v.get<int64_t>();
  }
  // Every field of the file was read: anything else is unknown to its version.
  void refuse_unread(const json& obj, const std::string& parent) const {
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      const std::string field = parent.empty() ? it.key() : parent + "." + it.key();
      if (!read.count(field))
        fail(field, "unknown field (not a field of " + version_name + "; see ../shared/spec/" + version_name + ".md)");
      if (it->is_object()) refuse_unread(*it, field);
    }
  }
  std::vector<std::string> strings(const json& obj, const std::string& parent, const char* key) const {
    const json& v = at(obj, parent, key);
    if (!v.is_array()) fail(parent + "." + key, "expected an array of strings");
    std::vector<std::string> out;
    for (const auto& e : v) {
      if (!e.is_string()) fail(parent + "." + key, "expected an array of strings");
      out.push_back(e.get<std::string>());
    }
    return out;
  }
};

// A field that came with a later version, by the version that brought it.
struct VersionedField {
  const char* field;
  int since;
};
constexpr std::array<VersionedField, 14> kVersionedFields = {{
    {"cdqa.roadside_slot", 2},
    {"cdqa.slot_fallback", 2},
    {"cdqa.unanswerable_answer", 2},
    {"cdqa.tier_moving_states", 2},
    {"views", 2},
    {"evaluation_decoding", 2},
    {"record_consistency", 2},
    {"limits", 2},
    {"cdqa.token_scheme", 3},
    {"cdqa.catalog_sources", 3},
    {"views.label_text", 3},
    {"evidence.motion.queue_lane_types", 3},
    {"evidence.motion.never_queued_classes", 3},
    {"evidence.motion.stopped_max_window_displacement_m", 3},
}};

const json* find_field(const json& j, const std::string& dotted) {
  const json* cur = &j;
  size_t start = 0;
  while (true) {
    const size_t dot = dotted.find('.', start);
    const std::string key = dotted.substr(start, dot == std::string::npos ? std::string::npos : dot - start);
    if (!cur->is_object()) return nullptr;
    const auto it = cur->find(key);
    if (it == cur->end()) return nullptr;
    cur = &*it;
    if (dot == std::string::npos) return cur;
    start = dot + 1;
  }
}

// A file states its version's behaviour by its version: it must not carry a later version's
// fields (a half-v3 file named rules-v2 would be ambiguous), and must carry all of its own.
void refuse_later_fields(const Reader& r, const json& j, int generation) {
  for (const auto& f : kVersionedFields)
    if (f.since > generation && find_field(j, f.field)) {
      const std::string later = "rules-v" + std::to_string(f.since);
      r.fail(f.field, std::string("not a ") + kRulesVersions[static_cast<size_t>(generation - 1)] +
                          " field (it came with " + later + "; name the file's version " + later + ")");
    }
}

// The fields rules-v3 adds: neutral hash tokens, the ego-side catalog, labels with distances.
void load_v3_fields(const Reader& r, const json& j, Rules& rules) {
  auto& qr = rules.cdqa;
  if (rules.generation < 3) {
    qr.token_scheme = TokenScheme::DistanceOrder;
    qr.catalog_ego_grounded_only = false;
    rules.views.label_distance = false;
    return;
  }
  const json& q = j.at("cdqa");
  const json& ts = r.at(q, "cdqa", "token_scheme");
  if (ts == "sha256_mod900") qr.token_scheme = TokenScheme::Sha256Mod900;
  else if (ts == "distance_order") qr.token_scheme = TokenScheme::DistanceOrder;
  else r.fail("cdqa.token_scheme", "expected \"sha256_mod900\" or \"distance_order\"");
  const auto sources = r.strings(q, "cdqa", "catalog_sources");
  auto has = [&](const char* s) { return std::find(sources.begin(), sources.end(), s) != sources.end(); };
  for (const auto& s : sources)
    if (s != "both" && s != "ego_only" && s != "infra_only")
      r.fail("cdqa.catalog_sources", "unknown source '" + s + "' (expected both, ego_only, infra_only)");
  if (!has("both") || !has("ego_only"))
    r.fail("cdqa.catalog_sources", "expected [\"both\", \"ego_only\"] (rules-v3) or all three sources");
  qr.catalog_ego_grounded_only = !has("infra_only");
  const json& lt = r.at(j.at("views"), "views", "label_text");
  if (lt == "token_distance") rules.views.label_distance = true;
  else if (lt == "token") rules.views.label_distance = false;
  else r.fail("views.label_text", "expected \"token_distance\" (O417 23.4 m) or \"token\"");
}

// The fields rules-v2 adds.
void load_v2_fields(const Reader& r, const json& j, Rules& rules) {
  const json& q = j.at("cdqa");
  if (rules.generation < 2) {
    rules.cdqa.roadside_slot = RoadsideSlotRule::Nearest;
    rules.cdqa.slot_fallback = false;
    rules.cdqa.null_when_unanswerable = false;
    rules.cdqa.tier_moving_states.clear();
    rules.views.enabled = false;
    rules.decoding.present = false;
    return;
  }
  auto& qr = rules.cdqa;
  const json& slot = r.at(q, "cdqa", "roadside_slot");
  if (slot == "nearest") qr.roadside_slot = RoadsideSlotRule::Nearest;
  else if (slot == "sha256_excluding_nearest") qr.roadside_slot = RoadsideSlotRule::HashExcludingNearest;
  else r.fail("cdqa.roadside_slot", "expected \"sha256_excluding_nearest\" or \"nearest\"");
  const json& fb = r.at(q, "cdqa", "slot_fallback");
  if (!fb.is_boolean()) r.fail("cdqa.slot_fallback", "expected true or false");
  qr.slot_fallback = fb.get<bool>();
  const json& un = r.at(q, "cdqa", "unanswerable_answer");
  if (un.is_null()) qr.null_when_unanswerable = true;
  else if (un == "Unable to determine") qr.null_when_unanswerable = false;
  else r.fail("cdqa.unanswerable_answer", "expected null or \"Unable to determine\"");
  qr.tier_moving_states = r.strings(q, "cdqa", "tier_moving_states");
  static constexpr std::array<const char*, 6> kStates = {"parked", "stopped_at_signal", "turning",
                                                         "moving_slowly", "going_straight", "unknown"};
  for (const auto& s : qr.tier_moving_states)
    if (std::find(kStates.begin(), kStates.end(), s) == kStates.end())
      r.fail("cdqa.tier_moving_states", "unknown motion state '" + s + "'");

  const json& v = r.at(j, "", "views");
  auto& vr = rules.views;
  vr.enabled = true;
  vr.pixel_budget = r.integer64(v, "views", "pixel_budget");
  vr.side_multiple = r.integer(v, "views", "side_multiple");
  vr.line_px = r.integer(v, "views", "line_px");
  vr.min_text_height_px = r.integer(v, "views", "min_text_height_px");
  vr.jpeg_quality = r.integer(v, "views", "jpeg_quality");
  if (vr.pixel_budget < 1024 || vr.pixel_budget > (int64_t{1} << 28))
    r.fail("views.pixel_budget", "expected 1024 to 268435456 pixels");
  if (vr.side_multiple < 1) r.fail("views.side_multiple", "expected a positive integer");
  if (vr.line_px < 1) r.fail("views.line_px", "expected a positive integer");
  if (vr.min_text_height_px < 1 || vr.min_text_height_px > 256)
    r.fail("views.min_text_height_px", "expected 1 to 256 pixels");
  if (vr.jpeg_quality < 1 || vr.jpeg_quality > 100) r.fail("views.jpeg_quality", "expected 1 to 100");
  const json& col = r.at(v, "views", "colour_bgr");
  if (!col.is_array() || col.size() != 3) r.fail("views.colour_bgr", "expected 3 integers 0-255");
  for (size_t i = 0; i < 3; ++i) {
    if (!col[i].is_number_integer() || col[i].get<int>() < 0 || col[i].get<int>() > 255)
      r.fail("views.colour_bgr", "expected 3 integers 0-255");
    vr.colour_bgr[i] = col[i].get<int>();
  }

  const json& d = r.at(j, "", "evaluation_decoding");
  auto& dr = rules.decoding;
  dr.present = true;
  dr.temperature = r.number(d, "evaluation_decoding", "temperature");
  dr.repetition_penalty = r.number(d, "evaluation_decoding", "repetition_penalty");
  dr.max_new_tokens = r.integer(d, "evaluation_decoding", "max_new_tokens");
  dr.cdqa_image_pixel_budget = r.integer64(d, "evaluation_decoding", "cdqa_image_pixel_budget");
  dr.cp_image_pixel_budget = r.integer64(d, "evaluation_decoding", "cp_image_pixel_budget");
  if (dr.max_new_tokens < 1) r.fail("evaluation_decoding.max_new_tokens", "expected a positive integer");
  if (dr.temperature < 0 || dr.temperature > 2) r.fail("evaluation_decoding.temperature", "expected 0 to 2");
  if (dr.repetition_penalty <= 0) r.fail("evaluation_decoding.repetition_penalty", "expected a positive number");
  for (const auto& [key, value] : {std::pair{"cdqa_image_pixel_budget", dr.cdqa_image_pixel_budget},
                                   std::pair{"cp_image_pixel_budget", dr.cp_image_pixel_budget}})
    if (value < 1024) r.fail(std::string("evaluation_decoding.") + key, "expected at least 1024 pixels");
}

// rules-v3's motion fields (the map rule's evidence.motion.queue_lane_types and
// never_queued_classes, and stopped_max_window_displacement_m): required from v3 on; an older
// file carrying them was refused by refuse_later_fields.
void load_motion_v3_fields(const Reader& r, const json& mo, Rules& rules) {
  if (rules.generation < 3) return;
  auto& m = rules.evidence.motion;
  m.queue_lane_types = r.strings(mo, "evidence.motion", "queue_lane_types");
  if (m.queue_lane_types.empty()) r.fail("evidence.motion.queue_lane_types", "expected at least one lane type");
  m.never_queued_classes = r.strings(mo, "evidence.motion", "never_queued_classes");
  for (const auto& c : m.never_queued_classes)
    if (!spd::parse_class(c))
      r.fail("evidence.motion.never_queued_classes", "unknown SPD class '" + c + "'");
  m.stopped_max_window_displacement_m = r.number(mo, "evidence.motion", "stopped_max_window_displacement_m");
  if (m.stopped_max_window_displacement_m < 0)
    r.fail("evidence.motion.stopped_max_window_displacement_m", "expected a non-negative number");
}

}  // namespace

std::filesystem::path default_rules_path() { return templates_dir() / (std::string(kDefaultRulesVersion) + ".json"); }

Rules load_rules(const std::filesystem::path& path) {
  const std::string bytes = read_file_bytes(path);
  Reader r{path.string(), {}, {}};
  json j;
  try {
    j = json::parse(bytes);
  } catch (const json::parse_error& e) {
    throw RulesError(path.string() + ": malformed JSON: " + e.what());
  }
  if (!j.is_object()) throw RulesError(path.string() + ": expected a JSON object");
  Rules rules;
  rules.path = path.string();
  rules.sha256 = sha256_hex(bytes);
  const json& ver = r.at(j, "", "rules_version");
  if (!ver.is_string()) r.fail("rules_version", "expected a string such as \"rules-v3\"");
  rules.version = ver.get<std::string>();
  const auto known = std::find_if(kRulesVersions.begin(), kRulesVersions.end(),
                                  [&](const char* v) { return rules.version == v; });
  if (known == kRulesVersions.end())
    r.fail("rules_version", "unknown version '" + rules.version + "' (expected rules-v1, rules-v2 or rules-v3)");
  rules.generation = static_cast<int>(known - kRulesVersions.begin()) + 1;
  r.version_name = rules.version;
  refuse_later_fields(r, j, rules.generation);
  if (const json& d = r.at(j, "", "description"); !d.is_string()) r.fail("description", "expected a string");

  rules.keyframe_window = r.integer(r.at(j, "", "keyframes"), "keyframes", "window_frames");
  if (rules.keyframe_window <= 0) r.fail("keyframes.window_frames", "expected a positive integer");
  rules.keep_splits = r.strings(r.at(j, "", "split"), "split", "keep");
  for (const auto& s : rules.keep_splits)
    if (s != "train" && s != "val" && s != "test") r.fail("split.keep", "unknown split '" + s + "' (expected train, val, test)");

  const json& p = r.at(j, "", "planning");
  const auto times = r.at(p, "planning", "waypoint_times_s");
  if (!times.is_array() || times.size() != 6) r.fail("planning.waypoint_times_s", "expected 6 numbers");
  for (size_t i = 0; i < 6; ++i) {
    if (!times[i].is_number()) r.fail("planning.waypoint_times_s", "expected 6 numbers");
    rules.planning.waypoint_times_s[i] = times[i].get<double>();
    if (!(rules.planning.waypoint_times_s[i] > (i ? rules.planning.waypoint_times_s[i - 1] : 0.0)))
      r.fail("planning.waypoint_times_s", "expected 6 increasing positive times");
  }
  rules.planning.horizon_last_frame_min_s = r.positive(p, "planning", "horizon_last_frame_min_s");
  rules.planning.horizon_max_gap_s = r.positive(p, "planning", "horizon_max_gap_s");
  rules.planning.v0_window_s = r.positive(p, "planning", "v0_window_s");
  rules.planning.step_s = r.positive(p, "planning", "step_s");
  const json& c = r.at(p, "planning", "command");
  auto& cr = rules.planning.command;
  cr.stop_max_final_displacement_m = r.positive(c, "planning.command", "stop_max_final_displacement_m");
  cr.turn_min_heading_rad = r.number_in(c, "planning.command", "turn_min_heading_rad", 0.0, 3.14159266);
  cr.turn_min_lateral_m = r.positive(c, "planning.command", "turn_min_lateral_m");
  cr.lateral_shift_min_lateral_m = r.positive(c, "planning.command", "lateral_shift_min_lateral_m");
  cr.slow_down_min_v0_mps = r.number_in(c, "planning.command", "slow_down_min_v0_mps", 0.0, 1e9);
  cr.slow_down_max_ratio = r.number_in(c, "planning.command", "slow_down_max_ratio", 0.0, 1.0);
  // The command ids are the paper's (Appendix, Table 'commands'): fixed, checked, not tunable.
  const json& ids = r.at(p, "planning", "command_ids");
  static constexpr std::array<const char*, 7> kCommands = {"GO_STRAIGHT", "TURN_LEFT", "TURN_RIGHT", "LATERAL_SHIFT",
                                                           "STOP",        "SLOW_DOWN", "UNKNOWN"};
  for (size_t i = 0; i < kCommands.size(); ++i)
    if (r.integer(ids, "planning.command_ids", kCommands[i]) != static_cast<int>(i))
      r.fail(std::string("planning.command_ids.") + kCommands[i], "expected " + std::to_string(i));
  const json& m = r.at(p, "planning", "maneuver_qa");
  auto& mr = rules.planning.maneuver_qa;
  mr.change_lane_min_lateral_m = r.positive(m, "planning.maneuver_qa", "change_lane_min_lateral_m");
  mr.brake_max_forward_m = r.number(m, "planning.maneuver_qa", "brake_max_forward_m");
  mr.brake_max_dv_mps = r.number_in(m, "planning.maneuver_qa", "brake_max_dv_mps", -1e9, 0.0);
  mr.slow_max_dv_mps = r.number_in(m, "planning.maneuver_qa", "slow_max_dv_mps", -1e9, 0.0);
  mr.accelerate_min_dv_mps = r.number_in(m, "planning.maneuver_qa", "accelerate_min_dv_mps", 0.0, 1e9);

  const json& e = r.at(j, "", "evidence");
  auto& er = rules.evidence;
  er.match_radius_m = r.positive(e, "evidence", "match_radius_m");
  const json& pb = r.at(e, "evidence", "position_bin");
  er.front_rear_min_forward_m = r.positive(pb, "evidence.position_bin", "front_rear_min_forward_m");
  er.left_right_min_lateral_m = r.positive(pb, "evidence.position_bin", "left_right_min_lateral_m");
  const json& mo = r.at(e, "evidence", "motion");
  auto& mor = er.motion;
  mor.window_half_s = r.positive(mo, "evidence.motion", "window_half_s");
  mor.min_observations = r.integer(mo, "evidence.motion", "min_observations");
  if (mor.min_observations < 2) r.fail("evidence.motion.min_observations", "expected at least 2");
  mor.stopped_max_speed_mps = r.positive(mo, "evidence.motion", "stopped_max_speed_mps");
  mor.parked_max_track_displacement_m = r.positive(mo, "evidence.motion", "parked_max_track_displacement_m");
  mor.turning_min_yaw_change_deg = r.number_in(mo, "evidence.motion", "turning_min_yaw_change_deg", 0.0, 180.0);
  mor.moving_slowly_max_speed_mps = r.positive(mo, "evidence.motion", "moving_slowly_max_speed_mps");
  load_motion_v3_fields(r, mo, rules);
  const json& hd = r.at(e, "evidence", "heading");
  er.heading_same_max_deg = r.number_in(hd, "evidence.heading", "same_max_deg", 0.0, 180.0);
  er.heading_opposite_min_deg = r.number_in(hd, "evidence.heading", "opposite_min_deg", er.heading_same_max_deg, 180.0);

  const json& q = r.at(j, "", "cdqa");
  auto& qr = rules.cdqa;
  qr.catalog_max_distance_m = r.positive(q, "cdqa", "catalog_max_distance_m");
  qr.query_max_distance_m = r.number_in(q, "cdqa", "query_max_distance_m", 0.0, qr.catalog_max_distance_m);
  qr.future_s = r.positive(q, "cdqa", "future_s");
  qr.future_tolerance_s = r.number_in(q, "cdqa", "future_tolerance_s", 0.0, qr.future_s);
  qr.relative_distance_min_margin_m = r.number_in(q, "cdqa", "relative_distance_min_margin_m", 0.0, 1e9);
  qr.relative_distance_margin_ratio = r.number_in(q, "cdqa", "relative_distance_margin_ratio", 0.0, 1.0);
  qr.tier_high_max_distance_m = r.positive(q, "cdqa", "tier_high_max_distance_m");
  qr.tier_high_min_forward_m = r.number(q, "cdqa", "tier_high_min_forward_m");
  qr.tier_medium_max_distance_m =
      r.number_in(q, "cdqa", "tier_medium_max_distance_m", qr.tier_high_max_distance_m, 1e9);
  qr.decision_change_max_lateral_m = r.positive(q, "cdqa", "decision_change_max_lateral_m");
  qr.decision_change_path_extension_m = r.number_in(q, "cdqa", "decision_change_path_extension_m", 0.0, 1e9);
  // Distances print one way everywhere (catalog, answers, labels); the field documents it.
  if (r.at(q, "cdqa", "distance_format") != "%.1f m") r.fail("cdqa.distance_format", "expected \"%.1f m\"");
  load_v2_fields(r, j, rules);
  load_v3_fields(r, j, rules);

  const json& l4 = r.at(j, "", "l4");
  auto& lr = rules.l4;
  lr.critical_non_parked_max_distance_m = r.positive(l4, "l4", "critical_non_parked_max_distance_m");
  lr.critical_any_max_distance_m = r.positive(l4, "l4", "critical_any_max_distance_m");
  lr.critical_behind_penalty_m = r.number_in(l4, "l4", "critical_behind_penalty_m", 0.0, 1e9);
  lr.critical_behind_forward_m = r.number(l4, "l4", "critical_behind_forward_m");
  lr.critical_max_objects = r.integer(l4, "l4", "critical_max_objects");
  if (lr.critical_max_objects < 1) r.fail("l4.critical_max_objects", "expected a positive integer");
  lr.part_headings = r.strings(l4, "l4", "part_headings");
  if (lr.part_headings.size() != 3) r.fail("l4.part_headings", "expected exactly 3 headings");
  lr.forbidden_lines = r.strings(l4, "l4", "forbidden_lines");
  lr.forbidden_phrases = r.strings(l4, "l4", "forbidden_phrases");

  // rules-v1 predates the check (refuse_later_fields refused it there); later versions state it.
  if (rules.generation >= 2) {
    const json& rc = r.at(j, "", "record_consistency");
    const json& b = r.at(rc, "record_consistency", "behavior");
    const json& k = r.at(rc, "record_consistency", "risk");
    RecordConsistencyRules rcr;
    rcr.slow_max_speed_mps = r.positive(b, "record_consistency.behavior", "slow_max_speed_mps");
    rcr.slow_max_speed_ratio = r.number_in(b, "record_consistency.behavior", "slow_max_speed_ratio", 0.0, 1.0);
    rcr.turn_min_heading_change_deg =
        r.number_in(b, "record_consistency.behavior", "turn_min_heading_change_deg", 0.0, 180.0);
    rcr.turn_min_lateral_m = r.positive(b, "record_consistency.behavior", "turn_min_lateral_m");
    rcr.accelerate_min_speed_gain_mps = r.positive(b, "record_consistency.behavior", "accelerate_min_speed_gain_mps");
    rcr.risk_high_max_distance_m = r.positive(k, "record_consistency.risk", "high_max_distance_m");
    rcr.risk_low_min_distance_m = r.number(k, "record_consistency.risk", "low_min_distance_m");
    if (rcr.risk_low_min_distance_m < rcr.risk_high_max_distance_m)
      r.fail("record_consistency.risk.low_min_distance_m", "expected at least high_max_distance_m");
    rules.record_consistency = rcr;
  }
  // rules-v1 files take the default limits (refuse_later_fields refused the section there).
  if (rules.generation >= 2) {
    const json& lim = r.at(j, "", "limits");
    const int text = r.integer(lim, "limits", "text_field_max_chars");
    const int note = r.integer(lim, "limits", "note_max_chars");
    if (text < 1) r.fail("limits.text_field_max_chars", "expected a positive integer");
    if (note < 1) r.fail("limits.note_max_chars", "expected a positive integer");
    rules.limits = {static_cast<size_t>(text), static_cast<size_t>(note)};
  }
  r.refuse_unread(j, "");
  return rules;
}

}  // namespace covlm
