// `covlm build`: the rule stages (keyframes, evidence, planning, cdqa) from a V2X-Seq-SPD tree
// into the work database, then the drafts and checks stages (builder/drafts/drafting.h). Each stage works sequence by sequence, commits each sequence in one
// transaction with the digest of its inputs, and skips sequences already done with the same
// inputs: a killed build resumes where it stopped, and the result does not depend on the
// number of threads.
#pragma once

#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "builder/drafts/drafting.h"
#include "builder/spd/reader.h"

namespace covlm {

struct BuildOptions {
  std::filesystem::path spd_root;
  std::filesystem::path work_db;
  std::vector<std::string> stages{"keyframes", "evidence", "planning", "cdqa"};
  std::filesystem::path split_file;  // empty: the official split
  std::filesystem::path rules_file;  // empty: templates/rules-v3.json (the default rules)
  std::filesystem::path templates_dir;  // empty: templates_dir()
  int threads = 0;                   // 0: hardware threads
  // The reader's tolerances and label fixes, as `covlm inspect` takes them (threads and media
  // checks are the build's own).
  spd::ReadOptions read;
  bool allow_problems = false;       // build without the frames the reader reports problems for
  bool wait = false;                 // wait for another build of the same database instead of refusing
  FILE* log = stderr;                // progress and timings; nullptr for silence
  DraftOptions drafts;               // the drafts and checks stages (paths filled from the above)
};

struct StageReport {
  std::string stage;
  int sequences_run = 0, sequences_skipped = 0;
  int frames = 0;
  double seconds = 0;
};

struct BuildReport {
  double read_seconds = 0;
  std::vector<StageReport> stages;
  std::vector<std::string> problems;  // the reader's, when allowed
  std::vector<spd::ReaderNote> notes; // what the reader handled by rule (docs/spd-reader.md)
  spd::LabelFixReport label_fixes;    // what --label-fixes did
  // With problems allowed: the vehicle frame ids of the cooperative pairs left out because a
  // problem concerns the pair, its vehicle or its roadside frame (sorted; ids quoted as read).
  std::vector<std::string> excluded_pairs;
  int excluded_vehicle_frames = 0;    // left out of the ego tracks for the same reason
  int dropped_sequences = 0;          // in no kept split (test, or not listed)
  // rules-v3's map rule: the time to find each sequence's map, read the maps and index their
  // lanes, and every problem of a map not used (its sequences keep the track rule).
  double map_seconds = 0;
  std::vector<std::string> map_problems;
  std::optional<DraftReport> drafts;
  std::optional<CheckStageReport> checks;
};

// Throws std::runtime_error with a clear message on bad input (reader problems unless allowed,
// a bad rules/split/templates file, a stage run before the stage it needs, a damaged database,
// another build holding the database). A build that fails before committing anything leaves a
// database it created absent and an existing one's provenance (meta) untouched.
BuildReport run_build(const BuildOptions& options);

// The stages in data-flow order: keyframes, evidence, planning, cdqa, drafts, checks.
std::vector<std::string> stage_names();
// The stages whose rows are computed from `stage`'s, directly or not (its invalidation set).
std::vector<std::string> stages_reading(const std::string& stage);

}  // namespace covlm
