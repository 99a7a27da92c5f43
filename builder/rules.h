// The versioned rules file (templates/rules-v2.json by default; rules-v1.json stays loadable):
// every threshold of the rule layers, loaded at run time and recorded with its hash in every
// output. What v2 changes (../shared/spec/rules-v2.md) is expressed as parameters below; a v1
// file has none of them and gets v1's behaviour, named by its version, never by a default.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace covlm {

struct CommandRules {
  double stop_max_final_displacement_m = 1.0;
  double turn_min_heading_rad = 0.35;
  double turn_min_lateral_m = 1.0;
  double lateral_shift_min_lateral_m = 1.0;
  double slow_down_min_v0_mps = 1.0;
  double slow_down_max_ratio = 0.7;
};

struct ManeuverQaRules {
  double change_lane_min_lateral_m = 1.5;
  double brake_max_forward_m = 2.0;
  double brake_max_dv_mps = -3.0;
  double slow_max_dv_mps = -1.0;
  double accelerate_min_dv_mps = 1.0;
};

struct PlanningRules {
  std::array<double, 6> waypoint_times_s{0.5, 1.0, 1.5, 2.0, 2.5, 3.0};
  double horizon_last_frame_min_s = 2.95;
  double horizon_max_gap_s = 0.35;
  double v0_window_s = 0.5;
  double step_s = 0.5;
  CommandRules command;
  ManeuverQaRules maneuver_qa;
};

struct MotionRules {
  double window_half_s = 1.5;
  int min_observations = 3;
  double stopped_max_speed_mps = 0.5;
  double parked_max_track_displacement_m = 1.0;
  double turning_min_yaw_change_deg = 15.0;
  double moving_slowly_max_speed_mps = 2.5;
};

struct EvidenceRules {
  double match_radius_m = 3.0;
  double front_rear_min_forward_m = 5.0;
  double left_right_min_lateral_m = 2.0;
  MotionRules motion;
  double heading_same_max_deg = 45.0;
  double heading_opposite_min_deg = 135.0;
};

// How O_r (= O_b) is chosen among the roadside-only candidates.
enum class RoadsideSlotRule : unsigned char {
  Nearest,                 // rules-v1: the nearest non-parked infra_only object (prints an answer)
  HashExcludingNearest,    // rules-v2: smallest SHA-256("{sample_id}:{coop token}"), never the
                           // nearest infra_only object when there are two or more candidates
};

struct CdqaRules {
  RoadsideSlotRule roadside_slot = RoadsideSlotRule::HashExcludingNearest;
  // A slot without a candidate falls back (source, then whole catalog) and is ineligible, rather
  // than printing "[none]" (v1).
  bool slot_fallback = true;
  // An answer that cannot be computed is JSON null and not drafted (v2), or v1's
  // "Unable to determine" for relative distance.
  bool null_when_unanswerable = true;
  // Motion states that count as "moving" for the evidence tier; empty: every non-parked state (v1).
  std::vector<std::string> tier_moving_states{"going_straight", "moving_slowly", "turning"};
  double catalog_max_distance_m = 150.0;
  double query_max_distance_m = 80.0;
  double future_s = 3.0;
  double future_tolerance_s = 0.15;
  double relative_distance_min_margin_m = 1.0;
  double relative_distance_margin_ratio = 0.05;
  double tier_high_max_distance_m = 30.0;
  double tier_high_min_forward_m = -5.0;
  double tier_medium_max_distance_m = 60.0;
  double decision_change_max_lateral_m = 3.5;
  double decision_change_path_extension_m = 15.0;
};

struct L4Rules {
  double critical_non_parked_max_distance_m = 50.0;
  double critical_any_max_distance_m = 15.0;
  double critical_behind_penalty_m = 25.0;
  double critical_behind_forward_m = -5.0;
  int critical_max_objects = 6;
  std::vector<std::string> part_headings;
  std::vector<std::string> forbidden_lines;
  std::vector<std::string> forbidden_phrases;
};

// Annotated views: what the model is shown in CDQA evaluation (rules-v2 "Annotated views").
struct ViewRules {
  bool enabled = true;            // false for rules-v1 (raw images are released)
  int64_t pixel_budget = 1048576;
  int side_multiple = 32;
  int line_px = 2;
  int min_text_height_px = 16;
  int jpeg_quality = 90;
  std::array<int, 3> colour_bgr{0, 255, 255};  // one colour for every box
};

// rules-v2 "Evaluation decoding", carried by the CDQA bundle and the CP prompts.
struct DecodingRules {
  bool present = true;  // false for rules-v1
  double temperature = 0.0;
  double repetition_penalty = 1.0;
  int max_new_tokens = 256;
  int64_t cdqa_image_pixel_budget = 1048576;
  int64_t cp_image_pixel_budget = 262144;
};

// rules-v2 "Drafted L3 answers": what a drafted behaviour or risk answer must agree with.
struct RecordConsistencyRules {
  // Object behaviour over the next 3 s (cdqa.future_s), checked in this order.
  double slow_max_speed_mps = 0.5;            // "Slow or stop": speed then below max(this,
  double slow_max_speed_ratio = 0.5;          //   this x its speed now)
  double turn_min_heading_change_deg = 15.0;  // "Change lane or turn": heading change, or
  double turn_min_lateral_m = 1.5;            //   this far sideways of its heading now
  double accelerate_min_speed_gain_mps = 1.0; // "Accelerate"; else "Continue"
  // Risk: "High" needs the object non-parked within the first; "Low" parked or beyond the second.
  double risk_high_max_distance_m = 30.0;
  double risk_low_min_distance_m = 60.0;
};

// How long a reviewed text may be (the "limits" section, required from rules-v2 on; rules-v1
// files get these defaults). Counted in characters (UTF-8 code points).
struct FieldLimits {
  size_t text_field_max_chars = 4000;  // any string of an annotation: a draft, a correction
  size_t note_max_chars = 2000;        // a decision's note and override note
};

struct Rules {
  std::string version;  // "rules-v2", "rules-v1"
  std::string sha256;   // of the file's bytes, as recorded in provenance
  std::string path;
  int keyframe_window = 5;
  std::vector<std::string> keep_splits{"train", "val"};
  PlanningRules planning;
  EvidenceRules evidence;
  CdqaRules cdqa;
  ViewRules views;
  DecodingRules decoding;
  L4Rules l4;
  // Present from rules-v2 on (required there); without it the record_consistency check is not run.
  std::optional<RecordConsistencyRules> record_consistency;
  FieldLimits limits;
};

// Throws std::runtime_error naming the file, the field and what was expected. Every field is
// required: a rules file that omits a threshold is an error, not a silent default. A file whose
// version is "rules-v1" must not carry the v2 fields and gets v1's behaviour for them.
Rules load_rules(const std::filesystem::path& path);
// templates_dir()/rules-v2.json
std::filesystem::path default_rules_path();

}  // namespace covlm
