// The benchmark release: everything `covlm export` writes from a work database,
// in the layout and with the field names the public CoVLM-Bench code reads
// (../shared/spec/covlm-bench-formats.md), provenance and extra fields beside them.
//
// Layout of DIR (every path below is relative to DIR):
//   l1_perception/{sample_id}.json, l1_motion_refined/{sample_id}.json   write_l1_files()
//   l2_scene_v1/{sample_id}.json      {sample_id, split, token, scene_token, ego_image, infra_image,
//                                      ego_view, roadside_view, complementary_observations,
//                                      review_status, provenance}
//   l3_vlm_qa_v1/{sample_id}.json     {sample_id, split, token, scene_token, ego_image, infra_image,
//                                      catalog: [{id, token, category, distance_m, position}],
//                                      (category: the public vocabulary, builder/layers/categories.h)
//                                      records: [{item_id, template_id, question, answer, reason,
//                                      answer_source, use, eligible, exclusion_reason, review_status,
//                                      rule_fields, provenance}], provenance}
//   l4_cot_v1/{sample_id}.json        one per CP example: split, token, scene_token, ego_image,
//                                      infra_image, gt_action{command, waypoints, horizon_sec,
//                                      natural_language}, l4_cot{scene_overview,
//                                      critical_objects_v2x, decision_reasoning},
//                                      critical_object_ids, infra_only_critical_ids,
//                                      input_bundle{l3_path, l2_path}, trajectory_grounded_infra_role,
//                                      critical_object_table[{label, id, aliases, distance_m,
//                                      instant_speed_mps, smoothed_speed_mps, motion_state_refined,
//                                      ...}], review_status, provenance
//   index.jsonl                       exactly the rows the public index builder writes from
//                                      l4_cot_v1/ with --target-parts 3 (exports/public_index.h), byte
//                                      for byte: sample_id, token, split, scene_token, ego_image,
//                                      infra_image, l4_path, l3_path, target_text, command, waypoints,
//                                      horizon_sec, critical_object_ids, infra_only_critical_ids
//   index_provenance.jsonl            one row per index row, same order: {sample_id, l4_item_id,
//                                      review_status, drafter, model, server_model, prompts_version,
//                                      prompt_sha256, version_no, origin, draft_status, checks}: who
//                                      wrote the row's target_text (the rows stay the builder's)
//   splits/train.txt, splits/val.txt  every key frame's sample id, sorted, one per line
//   cdqa_eval/prompts.jsonl           one row per (evaluation frame, condition): the stored bundle
//                                      (catalog with neutral tokens, the seven tasks) with `split`,
//                                      `image_pixel_budget`, `decoding` and `images` (exactly the
//                                      files the condition shows, in order); roadside_image is
//                                      {kind: paired|none|blank|shuffled, path, donor_sample_id?}
//   cdqa_eval/images/                 the annotated views (release_views.h): {sample}.ego.jpg,
//                                      {sample}.roadside.jpg, blank_{W}x{H}.jpg
//   cdqa_eval/references.jsonl        one row per (evaluation frame, task): {sample_id, split, task,
//                                      kind, template_id, answer, options?, eligible, exclusion_reason}
//   cp_eval/references.jsonl          one row per CP example (both splits, whatever the review):
//                                      {sample_id, token, split, scene_token, command, waypoints,
//                                      horizon_sec}; what `covlm eval cp` scores against
//   cp_eval/prompts.jsonl             one row per CP example of the evaluation split: {sample_id,
//                                      split, token, ego_image, infra_image, shuffled_infra_image,
//                                      prompt, prompt_version, image_pixel_budget, max_new_tokens}
//   controls/shuffled.json            {seed, algorithm, assignments: [{sample_id, donor_sample_id,
//                                      donor_infra_image, ...}] for the evaluation frames,
//                                      splits: [{split, frames, donors, assigned, reason}]}
//   templates/                        byte copies of the rules file, the CDQA templates, the
//                                      evaluation bundle, the drafting prompts and the split file
//                                      the database was built with, and cp-prompt-v1.txt
//   stats/validation.json             the paper's annotation-validation table for this release
//   manifest.json                     written last: every other file {path, sha256, size} sorted
//                                      by path, and the provenance
//
// Decisions:
// - Paths in content are relative, never this machine's: image paths are the dataset-relative
//   paths of the frames table behind `dataset_prefix`; l3_path / l4_path / l2_path are
//   release-relative paths behind `release_prefix`. With the defaults both resolve from the
//   root of a checkout of the public code (data/V2X-Seq-SPD/, data/covlm_bench/); the L1 files
//   keep write_l1_files()'s unprefixed image paths.
// - Review gates the drafted layers (L2, L3, L4 items) and the index (its target_text is the
//   L4 text). Rule-computed files (L1, splits, CDQA and CP references, prompts, controls) are
//   always written: they follow from the records and the rules file, not from a reviewer. So
//   with every item pending and include_pending off, the release holds no l2/l3 folder, an
//   empty l4 folder, an empty index (the manifest says why) and everything else.
// - A layer's file for a frame is written when at least one of its items is included: the L3
//   file holds only the included records; L2 goes in with its item. The L4 folder is always
//   there (the public builder fails without it) and holds exactly the CP examples of the index:
//   an included rationale whose row the builder would skip (no image path) or whose target_text
//   the public three-part parser rejects is left out of both, like one not passed yet; the
//   manifest's `index` section and stats/validation.json count what was left out and why. An
//   index row's l3_path is null when the frame's L3 file is absent.
// - Categories are the public loader's (`category`) beside the SPD class (`category_raw`); the
//   export refuses a database whose objects carry any other word.
// - CDQA references are the rule answers with neutral tokens (cdqa_items.rule_answer), not the
//   reviewed L3 text, so a rejected L3 record leaves the references unchanged.
// - Evaluation frames: the CP examples of `eval_split` ("val", "train" or "all"), or every key
//   frame of it with `cdqa_eval_all_frames`. Every evaluation frame gets a shuffled-control
//   donor: a key frame of the same split (evaluated or not) from another sequence, each donor
//   used once (release_controls.h). A split where that is impossible (one sequence, say) gets
//   no assignment, no shuffled prompt rows and a warning, and shuffled.json says why.
// - Byte-identical output for the same database and options: sorted keys, numbers rounded by
//   fixed(), no clock, all reads in one SQLite read transaction (one snapshot).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "db/drafts_db.h"

namespace covlm::exports {

namespace fs = std::filesystem;

// Paper, Appendix "Zero-shot CP prompt" (sec:appendix-cot-template): the ego image then the
// matched roadside image; a command from the six classes and six waypoints at 0.5 s through
// 3.0 s in metres, lateral positive to the right and forward positive; only `command` and
// `waypoints`, as JSON; deterministic decoding, at most 256 new tokens, 262,144 pixels per image.
inline constexpr const char* kCpPromptVersion = "cp-prompt-v1";
inline constexpr const char* kCpPrompt =
    "The first image is the ego vehicle's front camera; the second is the matched roadside "
    "(infrastructure) camera at the same moment.\n"
    "Predict the ego vehicle's driving command and its trajectory over the next 3.0 seconds.\n"
    "command: one of GO_STRAIGHT, TURN_LEFT, TURN_RIGHT, LATERAL_SHIFT, STOP, SLOW_DOWN.\n"
    "waypoints: six [x_lateral, y_forward] positions at 0.5, 1.0, 1.5, 2.0, 2.5 and 3.0 s, in metres "
    "relative to the ego vehicle now, with lateral position positive to the right and longitudinal "
    "position positive forward.\n"
    "Answer with JSON only, exactly these two fields: "
    "{\"command\": \"<command>\", \"waypoints\": [[x, y], [x, y], [x, y], [x, y], [x, y], [x, y]]}";
inline constexpr int kCpMaxNewTokens = 256;
inline constexpr int64_t kCpImagePixelBudget = 262144;
inline constexpr int64_t kCdqaImagePixelBudget = 1048576;

struct ReleaseOptions {
  fs::path work_db, out;
  bool include_pending = false;
  std::string dataset_prefix = "data/V2X-Seq-SPD/";
  std::string release_prefix = "data/covlm_bench/";
  uint64_t control_seed = 20251;
  std::string eval_split = "val";     // "val", "train" or "all"
  bool cdqa_eval_all_frames = false;  // CDQA on every key frame of eval_split, not only CP examples
  // The statuses from the review decisions (db::item_statuses), read inside the release's one
  // snapshot, so a decision or correction committed meanwhile cannot pair a version with
  // another version's pass. Takes precedence over review_status.
  bool review_decisions = false;
  // "pass", "reject" or "pending" for an item's current version (tests plug statuses in here);
  // neither set: every version pending.
  std::function<std::string(const db::ItemVersion&)> review_status;
  bool force = false;  // replace an existing `out` (only after the new release is complete)
  // Empty: the whole release. {"L1"}: only l1_perception/ and l1_motion_refined/, into a new
  // release or (with force) replacing those two folders of an existing one, whose other files
  // are kept and whose manifest is rewritten to list what is there now (release_target.h).
  std::vector<std::string> layers;
  int threads = 2;     // drawing the annotated views (0: one per hardware thread)
  // Where the files the database was built with are; each is checked against the hash the
  // database recorded. Empty: templates_dir(), and the rules / prompts files named by version.
  fs::path templates_dir, rules_file, prompts_file;
};

struct ReleaseReport {
  fs::path out;
  int frames = 0;  // key frames (every one has its L1 files)
  int cp_examples = 0;
  int l2 = 0, l3 = 0, l4 = 0;  // items exported (L3: records)
  int index_rows = 0;          // = l4: the L4 folder and the index hold the same examples
  int left_out = 0;            // CP examples without an L4 file and index row (manifest: why)
  int l2_files = 0, l3_files = 0;
  int eval_frames = 0, controls = 0;  // CDQA evaluation frames; of them, those with a shuffled donor
  int files = 0;                      // in the manifest, plus the manifest
  int64_t bytes = 0;                  // likewise
  double seconds = 0;
  int64_t view_images = 0;     // annotated views and blanks written (rules-v2)
  int64_t images_decoded = 0;  // source JPEGs decoded for them: each once
  double view_seconds = 0;
  int64_t view_labels = 0;           // labels the views draw (cdqa_eval/views.jsonl)
  int64_t view_label_overlaps = 0;   // pairs of labels on one image that overlap: 0 wanted
  int64_t view_labels_unplaced = 0;  // labels that found no free place (not drawn)
  int64_t view_leader_lines = 0;     // labels placed away from their box
  int skipped_by_status = 0;  // current versions left out by their review status
  int undrafted = 0;          // items without any version
  std::vector<std::string> warnings;
};

// Writes the release into DIR.partial-<pid> beside `out` and swaps it in at the end
// (exports/release_target.h: the guards, the atomic replacement, leftovers); on any error the
// staging folder is removed and `out` is untouched. Throws std::runtime_error naming the
// problem: no work database, `out` refused (exists without `force`, a file, not a release, the
// source tree or the folder of the work database), a templates file whose hash differs from
// the one recorded at build time, a review status that is none of the three, an id that would
// make an unsafe path.
ReleaseReport write_release(const ReleaseOptions& options);

}  // namespace covlm::exports
