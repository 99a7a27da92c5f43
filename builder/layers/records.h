// The rule layers' records: what the builder computes per key frame and stores in the work
// database. Plain structs; every number in them comes from a rule in the rules file.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "builder/layers/planning.h"

namespace covlm {

// Source views of a cooperative box (rules-v1 "L1 object evidence").
enum class SourceView : uint8_t { Both, EgoOnly, InfraOnly, Unmatched };
std::string_view source_view_name(SourceView s);        // both, ego_only, infra_only, unmatched
std::string_view public_visibility_source(SourceView s);  // the public loader's: ... unknown
std::optional<SourceView> parse_source_view(std::string_view s);

enum class MotionState : uint8_t { Parked, StoppedAtSignal, Turning, MovingSlowly, GoingStraight, Unknown };
std::string_view motion_state_name(MotionState m);
std::optional<MotionState> parse_motion_state(std::string_view s);

enum class RelativeHeading : uint8_t { Same, Opposite, Crossing, Unknown };
std::string_view relative_heading_name(RelativeHeading h);  // "same direction", ...

// A key frame (sample) of the benchmark.
struct FrameRecord {
  std::string sample_id;      // {split}_{vehicle_frame}
  std::string split;          // train / val
  std::string sequence_id;
  std::string vehicle_frame;
  std::string infra_frame;    // as named by the cooperative pair (may be missing on disk)
  bool roadside_present = false;  // the pair's infrastructure frame exists in its data_info
  int64_t vehicle_timestamp_us = 0;  // vehicle point-cloud time: t0
  int64_t infra_timestamp_us = 0;
  std::string ego_image;      // relative to the dataset root
  std::string infra_image;
  bool complete_horizon = false;  // a CP example
};

struct ObjectRecord {
  int object_index = 0;       // index into the frame's cooperative label array
  std::string coop_token;
  std::string track_id;       // cooperative track id
  std::string category;       // the public vocabulary (builder/layers/categories.h)
  std::string category_raw;   // the SPD class, as in the label file
  std::string from_side;      // the cooperative label's own attribution: veh, inf or coop
  SourceView source = SourceView::Unmatched;
  std::string ego_label_token;    // matched ego-side label, empty if none
  std::string infra_label_token;  // matched roadside label, empty if none
  double ego_match_m = -1, infra_match_m = -1;  // planar distance to the matched label
  double local_x = 0, local_y = 0;  // vehicle LiDAR axes: forward, left
  double x_lateral = 0, y_forward = 0;  // waypoint convention: right, forward
  double distance_m = 0;      // planar
  double bearing_deg = 0;     // 0 ahead, positive right
  std::string position_bin;   // front, front_left, ..., overlap
  double speed_mps = 0;       // instantaneous, from the neighbouring track observations
  double yaw_rad = 0;         // label yaw in the vehicle LiDAR frame
  RelativeHeading heading = RelativeHeading::Unknown;
  MotionState motion = MotionState::Unknown;
  double smoothed_speed_mps = 0;
  double yaw_change_deg = 0;
  int track_frames_in_window = 0;
  double window_extent_sec = 0;
  // Distance from the ego 3 s later, if the track and the ego pose are observed then.
  std::optional<double> future_distance_m;
  // The object's own next 3 s (rules-v2 "record_consistency"), if it is observed then: its
  // speed, its heading change and how far it moved sideways of its heading now.
  std::optional<double> future_speed_mps;
  std::optional<double> future_heading_change_deg;
  std::optional<double> future_lateral_m;
};

// Which rule decided a sequence's stationary objects (rules-v3 "Motion states: parked or
// queued"): the map's lanes, or the track alone (no usable map, or rules before v3).
enum class MotionRule : uint8_t { Track, Map };
std::string_view motion_rule_name(MotionRule r);  // "track", "map"
std::optional<MotionRule> parse_motion_rule(std::string_view s);

struct SequenceMotionRecord {
  std::string sequence_id;
  MotionRule rule = MotionRule::Track;
  std::string map_file;  // "maps/{intersection_loc}.json"; empty when the sequence names none
  std::string note;      // why the track rule decided; empty under the map rule
};

struct PlanRecord {
  PlanningTarget target;
};

}  // namespace covlm
