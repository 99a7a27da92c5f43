// L1 object evidence (paper §3 "L1: Object evidence"; rules-v1 "L1 object evidence"): source
// views by matching cooperative boxes to each side's labels, ego-relative geometry, and motion
// states from the cooperative tracks in the world frame.
#pragma once

#include <string>
#include <unordered_map>
#include <vector>

#include "builder/layers/planning.h"
#include "builder/layers/records.h"
#include "builder/rules.h"
#include "builder/spd/lane_map.h"
#include "builder/spd/types.h"

namespace covlm {

// One observation of a cooperative track, in the world frame.
struct TrackObservation {
  int64_t t_us = 0;
  Eigen::Vector2d pos{0, 0};
  double yaw = 0;
};
using Track = std::vector<TrackObservation>;  // sorted by time

// A sequence's cooperative tracks (same track_id in the same sequence) over all its pairs.
struct SequenceTracks {
  std::unordered_map<std::string, Track> by_track;
};
// `pairs`: one sequence's cooperative pairs (any order).
SequenceTracks build_tracks(const spd::Dataset& ds, const std::vector<const spd::CoopPair*>& pairs);

// The poses of one sequence's vehicle frames, sorted by point-cloud time.
EgoTrack build_ego_track(const std::vector<const spd::VehicleFrame*>& frames);

struct SourceMatch {
  SourceView view = SourceView::Unmatched;
  int ego_label = -1, infra_label = -1;  // index into the side's label list
  double ego_m = -1, infra_m = -1;
};
// Greedy by planar distance, per side: each side label serves at most one cooperative box.
std::vector<SourceMatch> match_source_views(const std::vector<Eigen::Vector2d>& coop_xy,
                                            const std::vector<Eigen::Vector2d>& ego_xy,
                                            const std::vector<Eigen::Vector2d>& infra_xy,
                                            double radius_m);

struct MotionResult {
  MotionState state = MotionState::Unknown;
  double smoothed_speed_mps = 0;
  double yaw_change_deg = 0;
  int frames_in_window = 0;
  double window_extent_s = 0;
};
MotionResult classify_motion(const Track& track, int64_t t0_us, const MotionRules& rules);

// Speed from the observations next to t0 (central difference where both exist).
double instant_speed(const Track& track, int64_t t0_us);

std::string position_bin(double x_lateral, double y_forward, const EvidenceRules& rules);
RelativeHeading relative_heading(double object_world_yaw, double ego_world_yaw,
                                 const EvidenceRules& rules);

// Everything L1 says about one key frame's cooperative objects, in label order. `lanes`: the
// map of the sequence's intersection when the map rule decides (motion_map.h), else null.
std::vector<ObjectRecord> build_frame_evidence(const spd::Dataset& ds, const spd::CoopPair& pair,
                                               const SequenceTracks& tracks, const EgoTrack& ego,
                                               const Rules& rules, const spd::LaneIndex* lanes = nullptr);

}  // namespace covlm
