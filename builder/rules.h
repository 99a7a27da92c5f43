// The versioned rules file (templates/rules-v1.json): every threshold of the rule layers,
// loaded at run time and recorded with its hash in every output.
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

struct CdqaRules {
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

struct Rules {
  std::string version;  // "rules-v1"
  std::string sha256;   // of the file's bytes, as recorded in provenance
  std::string path;
  int keyframe_window = 5;
  std::vector<std::string> keep_splits{"train", "val"};
  PlanningRules planning;
  EvidenceRules evidence;
  CdqaRules cdqa;
  L4Rules l4;
  // Present from rules-v2 on (required there); without it the record_consistency check is not run.
  std::optional<RecordConsistencyRules> record_consistency;
};

// Throws std::runtime_error naming the file, the field and what was expected. Every field is
// required: a rules file that omits a threshold is an error, not a silent default.
Rules load_rules(const std::filesystem::path& path);
// templates_dir()/rules-v1.json
std::filesystem::path default_rules_path();

}  // namespace covlm
