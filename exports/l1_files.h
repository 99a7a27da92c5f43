// The L1 files the public CoVLM-Bench code reads (../shared/spec/covlm-bench-formats.md):
// l1_perception/{split}_{token}.json and l1_motion_refined/{split}_{token}.json.
#pragma once

#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "builder/layers/records.h"
#include "db/work_db.h"

namespace covlm::exports {

nlohmann::ordered_json l1_perception_json(const FrameRecord& f, const std::vector<ObjectRecord>& objects,
                                          const nlohmann::ordered_json& provenance);
// `motion`: the rule that decided the frame's sequence (`motion_rule`: "map" or "track"), null
// for a database built before it was recorded.
nlohmann::ordered_json l1_motion_json(const FrameRecord& f, const std::vector<ObjectRecord>& objects,
                                      const nlohmann::ordered_json& provenance,
                                      const SequenceMotionRecord* motion = nullptr);

// Provenance block from the work database's meta table.
nlohmann::ordered_json provenance_from_meta(db::WorkDb& db);

struct L1ExportReport {
  int frames = 0;
  int files = 0;
};

// Writes both folders under out_dir, which the caller stages (write_release writes into its
// staging folder). A sample id that would not make a safe file name is an error.
L1ExportReport write_l1_files(db::WorkDb& db, const std::filesystem::path& out_dir);

// Round to a fixed number of decimals so files are identical across platforms and runs.
double fixed(double v, int decimals = 3);

}  // namespace covlm::exports
