// What a V2X-Seq-SPD tree holds, computed from a loaded Dataset: for `covlm inspect` (text for
// people, JSON for scripts) and for stage reports.
#pragma once

#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include "builder/spd/types.h"
#include <nlohmann/json.hpp>

namespace covlm::spd {

struct SequenceSummary {
  std::string sequence_id;
  size_t vehicle_frames = 0, infra_frames = 0, coop_pairs = 0;
  // Vehicle point-cloud time span (last - first), seconds; 0 with fewer than two frames.
  double vehicle_span_s = 0;
  std::vector<std::string> intersections;  // distinct non-empty intersection_loc, both sides
};

// Objects per class in one label set.
struct ClassCounts {
  std::array<size_t, kNumClasses> by_class{};
  size_t total() const;
};

struct Summary {
  std::string root;
  size_t vehicle_frames = 0, infra_frames = 0, coop_pairs = 0;
  std::vector<SequenceSummary> sequences;  // sorted by id; from all three data_info files
  ClassCounts vehicle_lidar, vehicle_camera, infra_virtuallidar, infra_camera, coop;
  std::array<ClassCounts, 3> coop_by_side;             // indexed by FromSide (veh, inf, coop)
  size_t vehicle_images = 0, vehicle_pointclouds = 0;  // files present on disk
  size_t infra_images = 0, infra_pointclouds = 0;
  std::vector<std::string> maps;
  // The roadside virtuallidar_to_camera is a general 3x3 in the release (det about 0.83):
  // its determinant over the frames read, shown as information, not a problem.
  size_t infra_projections = 0;
  double infra_projection_det_min = 0, infra_projection_det_max = 0;
  size_t problems = 0;
};

Summary summarize(const Dataset& ds);

// Aligned plain-text tables, ending with a newline.
std::string render_text(const Summary& s);
nlohmann::ordered_json to_json(const Summary& s);

// What the reader handled by rule rather than as a problem (Dataset::notes) and what the label
// fixes did: a text block for inspect (empty when there is nothing to say) and its JSON.
std::string render_notes(const Dataset& ds);
nlohmann::ordered_json notes_json(const Dataset& ds);

}  // namespace covlm::spd
