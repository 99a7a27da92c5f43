#include "builder/rules.h"

#include <nlohmann/json.hpp>
#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include "builder/paths.h"
#include "builder/util/sha256.h"

namespace covlm {
namespace {

using json = nlohmann::json;

struct Reader {
  std::string file;

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw std::runtime_error(file + ": field '" + field + "': " + what);
  }
  const json& at(const json& obj, const std::string& parent, const char* key) const {
    const std::string field = parent.empty() ? key : parent + "." + key;
    if (!obj.is_object()) fail(parent, "expected an object");
    auto it = obj.find(key);
    if (it == obj.end()) fail(field, "missing (every rule is required)");
    return *it;
  }
  double number(const json& obj, const std::string& parent, const char* key) const {
    const json& v = at(obj, parent, key);
    if (!v.is_number()) fail(parent + "." + key, "expected a number, found " + std::string(v.type_name()));
    const double d = v.get<double>();
    if (!std::isfinite(d)) fail(parent + "." + key, "expected a finite number");
    return d;
  }
  int integer(const json& obj, const std::string& parent, const char* key) const {
    const json& v = at(obj, parent, key);
    if (!v.is_number_integer()) fail(parent + "." + key, "expected an integer");
    return v.get<int>();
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

// The fields rules-v2 adds. A v1 file states v1's behaviour by its version: it must not carry
// them (a half-v2 file named v1 would be ambiguous), and every other version must carry all.
void load_v2_fields(const Reader& r, const json& j, Rules& rules) {
  static constexpr const char* kV1 = "rules-v1";
  const json& q = j.at("cdqa");
  static constexpr std::array<const char*, 4> kCdqaKeys = {"roadside_slot", "slot_fallback", "unanswerable_answer",
                                                           "tier_moving_states"};
  if (rules.version == kV1) {
    for (const char* k : kCdqaKeys)
      if (q.contains(k)) r.fail(std::string("cdqa.") + k, "not a rules-v1 field (name the file's version rules-v2)");
    for (const char* k : {"views", "evaluation_decoding"})
      if (j.contains(k)) r.fail(k, "not a rules-v1 field (name the file's version rules-v2)");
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
  vr.pixel_budget = r.integer(v, "views", "pixel_budget");
  vr.side_multiple = r.integer(v, "views", "side_multiple");
  vr.line_px = r.integer(v, "views", "line_px");
  vr.min_text_height_px = r.integer(v, "views", "min_text_height_px");
  vr.jpeg_quality = r.integer(v, "views", "jpeg_quality");
  if (vr.pixel_budget < 1024) r.fail("views.pixel_budget", "expected at least 1024 pixels");
  if (vr.side_multiple < 1) r.fail("views.side_multiple", "expected a positive integer");
  if (vr.line_px < 1) r.fail("views.line_px", "expected a positive integer");
  if (vr.min_text_height_px < 1) r.fail("views.min_text_height_px", "expected a positive integer");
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
  dr.cdqa_image_pixel_budget = r.integer(d, "evaluation_decoding", "cdqa_image_pixel_budget");
  dr.cp_image_pixel_budget = r.integer(d, "evaluation_decoding", "cp_image_pixel_budget");
  if (dr.max_new_tokens < 1) r.fail("evaluation_decoding.max_new_tokens", "expected a positive integer");
}

}  // namespace

std::filesystem::path default_rules_path() { return templates_dir() / "rules-v2.json"; }

Rules load_rules(const std::filesystem::path& path) {
  const std::string bytes = read_file_bytes(path);
  Reader r{path.string()};
  json j;
  try {
    j = json::parse(bytes);
  } catch (const json::parse_error& e) {
    throw std::runtime_error(path.string() + ": malformed JSON: " + e.what());
  }
  Rules rules;
  rules.path = path.string();
  rules.sha256 = sha256_hex(bytes);
  const json& ver = r.at(j, "", "rules_version");
  if (!ver.is_string()) r.fail("rules_version", "expected a string such as \"rules-v2\"");
  rules.version = ver.get<std::string>();

  rules.keyframe_window = r.integer(r.at(j, "", "keyframes"), "keyframes", "window_frames");
  if (rules.keyframe_window <= 0) r.fail("keyframes.window_frames", "expected a positive integer");
  rules.keep_splits = r.strings(r.at(j, "", "split"), "split", "keep");

  const json& p = r.at(j, "", "planning");
  const auto times = r.at(p, "planning", "waypoint_times_s");
  if (!times.is_array() || times.size() != 6) r.fail("planning.waypoint_times_s", "expected 6 numbers");
  for (size_t i = 0; i < 6; ++i) {
    if (!times[i].is_number()) r.fail("planning.waypoint_times_s", "expected 6 numbers");
    rules.planning.waypoint_times_s[i] = times[i].get<double>();
  }
  rules.planning.horizon_last_frame_min_s = r.number(p, "planning", "horizon_last_frame_min_s");
  rules.planning.horizon_max_gap_s = r.number(p, "planning", "horizon_max_gap_s");
  rules.planning.v0_window_s = r.number(p, "planning", "v0_window_s");
  rules.planning.step_s = r.number(p, "planning", "step_s");
  const json& c = r.at(p, "planning", "command");
  auto& cr = rules.planning.command;
  cr.stop_max_final_displacement_m = r.number(c, "planning.command", "stop_max_final_displacement_m");
  cr.turn_min_heading_rad = r.number(c, "planning.command", "turn_min_heading_rad");
  cr.turn_min_lateral_m = r.number(c, "planning.command", "turn_min_lateral_m");
  cr.lateral_shift_min_lateral_m = r.number(c, "planning.command", "lateral_shift_min_lateral_m");
  cr.slow_down_min_v0_mps = r.number(c, "planning.command", "slow_down_min_v0_mps");
  cr.slow_down_max_ratio = r.number(c, "planning.command", "slow_down_max_ratio");
  const json& m = r.at(p, "planning", "maneuver_qa");
  auto& mr = rules.planning.maneuver_qa;
  mr.change_lane_min_lateral_m = r.number(m, "planning.maneuver_qa", "change_lane_min_lateral_m");
  mr.brake_max_forward_m = r.number(m, "planning.maneuver_qa", "brake_max_forward_m");
  mr.brake_max_dv_mps = r.number(m, "planning.maneuver_qa", "brake_max_dv_mps");
  mr.slow_max_dv_mps = r.number(m, "planning.maneuver_qa", "slow_max_dv_mps");
  mr.accelerate_min_dv_mps = r.number(m, "planning.maneuver_qa", "accelerate_min_dv_mps");

  const json& e = r.at(j, "", "evidence");
  auto& er = rules.evidence;
  er.match_radius_m = r.number(e, "evidence", "match_radius_m");
  const json& pb = r.at(e, "evidence", "position_bin");
  er.front_rear_min_forward_m = r.number(pb, "evidence.position_bin", "front_rear_min_forward_m");
  er.left_right_min_lateral_m = r.number(pb, "evidence.position_bin", "left_right_min_lateral_m");
  const json& mo = r.at(e, "evidence", "motion");
  auto& mor = er.motion;
  mor.window_half_s = r.number(mo, "evidence.motion", "window_half_s");
  mor.min_observations = r.integer(mo, "evidence.motion", "min_observations");
  mor.stopped_max_speed_mps = r.number(mo, "evidence.motion", "stopped_max_speed_mps");
  mor.parked_max_track_displacement_m = r.number(mo, "evidence.motion", "parked_max_track_displacement_m");
  mor.turning_min_yaw_change_deg = r.number(mo, "evidence.motion", "turning_min_yaw_change_deg");
  mor.moving_slowly_max_speed_mps = r.number(mo, "evidence.motion", "moving_slowly_max_speed_mps");
  const json& hd = r.at(e, "evidence", "heading");
  er.heading_same_max_deg = r.number(hd, "evidence.heading", "same_max_deg");
  er.heading_opposite_min_deg = r.number(hd, "evidence.heading", "opposite_min_deg");

  const json& q = r.at(j, "", "cdqa");
  auto& qr = rules.cdqa;
  qr.catalog_max_distance_m = r.number(q, "cdqa", "catalog_max_distance_m");
  qr.query_max_distance_m = r.number(q, "cdqa", "query_max_distance_m");
  qr.future_s = r.number(q, "cdqa", "future_s");
  qr.future_tolerance_s = r.number(q, "cdqa", "future_tolerance_s");
  qr.relative_distance_min_margin_m = r.number(q, "cdqa", "relative_distance_min_margin_m");
  qr.relative_distance_margin_ratio = r.number(q, "cdqa", "relative_distance_margin_ratio");
  qr.tier_high_max_distance_m = r.number(q, "cdqa", "tier_high_max_distance_m");
  qr.tier_high_min_forward_m = r.number(q, "cdqa", "tier_high_min_forward_m");
  qr.tier_medium_max_distance_m = r.number(q, "cdqa", "tier_medium_max_distance_m");
  qr.decision_change_max_lateral_m = r.number(q, "cdqa", "decision_change_max_lateral_m");
  qr.decision_change_path_extension_m = r.number(q, "cdqa", "decision_change_path_extension_m");
  load_v2_fields(r, j, rules);

  const json& l4 = r.at(j, "", "l4");
  auto& lr = rules.l4;
  lr.critical_non_parked_max_distance_m = r.number(l4, "l4", "critical_non_parked_max_distance_m");
  lr.critical_any_max_distance_m = r.number(l4, "l4", "critical_any_max_distance_m");
  lr.critical_behind_penalty_m = r.number(l4, "l4", "critical_behind_penalty_m");
  lr.critical_behind_forward_m = r.number(l4, "l4", "critical_behind_forward_m");
  lr.critical_max_objects = r.integer(l4, "l4", "critical_max_objects");
  lr.part_headings = r.strings(l4, "l4", "part_headings");
  if (lr.part_headings.size() != 3) r.fail("l4.part_headings", "expected exactly 3 headings");
  lr.forbidden_lines = r.strings(l4, "l4", "forbidden_lines");
  lr.forbidden_phrases = r.strings(l4, "l4", "forbidden_phrases");

  // rules-v1 predates the check; any later version must state its thresholds.
  const bool v1 = rules.version == "rules-v1";
  if (j.contains("record_consistency")) {
    if (v1) r.fail("record_consistency", "not a rules-v1 section (the check came with rules-v2)");
    const json& rc = r.at(j, "", "record_consistency");
    const json& b = r.at(rc, "record_consistency", "behavior");
    const json& k = r.at(rc, "record_consistency", "risk");
    RecordConsistencyRules rcr;
    rcr.slow_max_speed_mps = r.number(b, "record_consistency.behavior", "slow_max_speed_mps");
    rcr.slow_max_speed_ratio = r.number(b, "record_consistency.behavior", "slow_max_speed_ratio");
    rcr.turn_min_heading_change_deg = r.number(b, "record_consistency.behavior", "turn_min_heading_change_deg");
    rcr.turn_min_lateral_m = r.number(b, "record_consistency.behavior", "turn_min_lateral_m");
    rcr.accelerate_min_speed_gain_mps = r.number(b, "record_consistency.behavior", "accelerate_min_speed_gain_mps");
    rcr.risk_high_max_distance_m = r.number(k, "record_consistency.risk", "high_max_distance_m");
    rcr.risk_low_min_distance_m = r.number(k, "record_consistency.risk", "low_min_distance_m");
    if (rcr.risk_low_min_distance_m < rcr.risk_high_max_distance_m)
      r.fail("record_consistency.risk.low_min_distance_m", "expected at least high_max_distance_m");
    rules.record_consistency = rcr;
  } else if (!v1) {
    r.fail("record_consistency", "missing (required from rules-v2 on)");
  }
  if (j.contains("limits")) {
    if (v1) r.fail("limits", "not a rules-v1 section (rules-v1 files take the default limits)");
    const json& lim = r.at(j, "", "limits");
    const int text = r.integer(lim, "limits", "text_field_max_chars");
    const int note = r.integer(lim, "limits", "note_max_chars");
    if (text < 1) r.fail("limits.text_field_max_chars", "expected a positive integer");
    if (note < 1) r.fail("limits.note_max_chars", "expected a positive integer");
    rules.limits = {static_cast<size_t>(text), static_cast<size_t>(note)};
  } else if (!v1) {
    r.fail("limits", "missing (required from rules-v2 on)");
  }
  return rules;
}

}  // namespace covlm
