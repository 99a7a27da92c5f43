// What the review suites share: the tree they review (built once per process for both) and
// small helpers for decisions and counts.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "builder/synth/options.h"
#include "db/review_db.h"
#include "db/sqlite.h"

namespace covlm::testing {

// Two sequences of 40 frames with small key-frame images (the release draws its annotated
// views from them); the tree cache key is "review-integrity".
inline synth::SynthOptions review_integrity_tree_options() {
  synth::SynthOptions o;
  o.seed = 5;
  o.sequences = 2;
  o.frames = 40;
  o.images = synth::ImageMode::KeyFrames;
  o.width = 640;
  o.height = 360;
  return o;
}

inline int64_t count_rows(db::Connection& c, const std::string& sql) {
  db::Statement s(c, sql);
  s.step();
  return s.int64(0);
}

inline db::DecisionInput decision(const std::string& item, const std::string& reviewer, db::Verdict v,
                                  std::vector<std::string> cats = {}) {
  db::DecisionInput d;
  d.item_id = item;
  d.reviewer = reviewer;
  d.verdict = v;
  d.categories = std::move(cats);
  return d;
}

}  // namespace covlm::testing
