// The versioned rules file (templates/rules-v3.json by default; rules-v1.json and rules-v2.json
// stay loadable): every threshold of the rule layers, loaded at run time and recorded with its
// hash in every output. What v2 and v3 change (../shared/spec/rules-v2.md, rules-v3.md) is
// expressed as parameters below; an older file has none of a later version's fields and gets its
// own version's behaviour for them, named by its version, never by a default.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <stdexcept>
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
  // rules-v3 "Motion states: parked or queued", used when the sequence's intersection has a
  // map: a stationary object whose box centre lies inside a lane of one of these types waits in
  // a queue (stopped_at_signal) rather than being parked. Empty: no map rule (v1, v2).
  std::vector<std::string> queue_lane_types;
  // SPD classes the map rule leaves to the track rule (a cone stays parked, a pedestrian is
  // never queued).
  std::vector<std::string> never_queued_classes;
  // rules-v3: an object whose window moves at most this far is stopped however short the window
  // (over a few tenths of a second at a track's end, label jitter alone reads as > 0.5 m/s).
  // 0 before v3.
  double stopped_max_window_displacement_m = 0;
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

// How catalog objects get their neutral tokens.
enum class TokenScheme : unsigned char {
  DistanceOrder,  // rules-v1/v2: O1, O2, ... nearest first
  Sha256Mod900,   // rules-v3: O100-O999, 100 + (SHA-256("{sample_id}:{coop token}") mod 900), next free
};

struct CdqaRules {
  TokenScheme token_scheme = TokenScheme::Sha256Mod900;
  // Which catalog-eligible objects the prompt's catalog lists: every one (v1/v2), or only the
  // ego-grounded ones (v3 `catalog_sources: ["both", "ego_only"]`); the others still get tokens.
  bool catalog_ego_grounded_only = true;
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
  // What a label reads: the token (v2, `O7`), or the token and the catalog distance (v3,
  // `O417 23.4 m`, views.label_text "token_distance").
  bool label_distance = true;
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
  int generation = 3;   // the version's number: 1, 2 or 3
  std::string version;  // "rules-v3", "rules-v2", "rules-v1"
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

// The versions a rules file may name, oldest first.
inline constexpr std::array<const char*, 3> kRulesVersions = {"rules-v1", "rules-v2", "rules-v3"};
inline constexpr const char* kDefaultRulesVersion = "rules-v3";

// Throws RulesError naming the file, the field and what was expected. Every field is required:
// a rules file that omits a threshold is an error, not a silent default. So is a field the
// file's version does not know (a typo, or a later version's field: a v3 field in a file named
// rules-v2 would make a half-v3 file), an unknown version and a threshold out of its range.
struct RulesError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
Rules load_rules(const std::filesystem::path& path);
// templates_dir()/rules-v3.json
std::filesystem::path default_rules_path();

}  // namespace covlm
