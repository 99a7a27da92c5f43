// The `drafts` and `checks` stages (docs/drafting.md): L2 scene descriptions per frame,
// L3 answers and reasons for the 16 templates, L4 rationales per CP example, drafted by a
// Qwen3-VL server over HTTP or by the offline drafter, held to the records by the checks, and
// stored as item versions with their provenance.
//
// Every answer is committed with its request-cache row as it arrives, so a killed run loses
// nothing it was told and a rerun asks only for what is missing; a cached request is never
// sent again unless `refresh`. A draft that fails a check is asked again with the failures in
// the prompt, up to `max_attempts`, then kept with its failures recorded.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "builder/layers/layer.h"
#include "builder/vlm/client.h"

namespace covlm::drafts {
class BatchHooks;
}

namespace covlm {

struct DraftOptions {
  std::filesystem::path spd_root;       // where the frames' images are (the HTTP drafter)
  std::filesystem::path work_db;
  std::filesystem::path rules_file;     // empty: templates/rules-v3.json (the default rules)
  std::filesystem::path templates_dir;  // empty: the toolkit's
  std::filesystem::path prompts_file;   // empty: templates/draft-prompts-v1.json
  std::string drafter = "offline";      // offline | http
  vlm::ClientConfig client;             // the HTTP drafter's server(s)
  int64_t image_pixel_budget = 1048576;
  int max_attempts = 3;                 // per item, the first included
  double max_fail_share = 0.5;          // more of this run's drafts failing their checks: exit 5 (cli)
  bool refresh = false;                 // ask again even when the request is cached
  std::vector<Layer> layers{kDraftedLayers.begin(), kDraftedLayers.end()};
  int64_t limit = 0;                    // draft at most this many items in this run (0: all)
  bool regenerate = false;              // draft the items reviewers asked to regenerate, not new ones
  bool preflight = true;                // GET /v1/models on each server before drafting (http)
  int print_failures = 20;              // check failures printed per run (all are in covlm stats --failures)
  int max_tokens_after_cut = 0;         // the one re-ask of an answer cut at max_tokens (0: twice max_tokens)
  double progress_interval_s = 10;      // a progress line this often when the log is not a terminal
  FILE* log = stderr;
  // Set: no server; requests go to batch files and answers come from them (builder/drafts/
  // batch_hooks.h, the http drafter's options shape the requests).
  drafts::BatchHooks* batch = nullptr;
};

struct DraftReport {
  int64_t items = 0;             // of the selected layers
  int64_t already_drafted = 0;   // had a version before this run
  int64_t drafted = 0;           // versions written by this run
  int64_t passed = 0;            // of those, passing every check
  int64_t kept_with_failures = 0;
  int64_t no_draft = 0;          // the server gave no usable answer (error recorded; a rerun retries)
  int64_t blocked = 0;           // L3/L4 items whose frame has no L2 description yet (a rerun asks them)
  int64_t waiting_for_failed_l2 = 0;  // L3/L4 items whose frame's L2 failed its checks: not asked
  int64_t requests_sent = 0;     // answered over HTTP in this run
  int64_t cache_hits = 0;        // answers replayed from the request cache
  int64_t reasks = 0;            // attempts after a failed check
  int64_t truncated_accepted = 0;  // finish_reason "length" with complete, schema-valid JSON: kept
  int64_t not_started = 0;       // items this run did not get to (it gave up), or whose request it gave up
  int64_t batch_pending = 0;     // batch mode: requests without an answer in the batch output (the next round)
  std::string gave_up;           // why the run stopped early ("" when it did not): each server's last error
  size_t image_encodings = 0;
  std::vector<vlm::PrefixCounts> prefix;  // per server: requests, image prefills (the client's prefix report)
  double seconds = 0;
  std::string summary;           // the progress model's counts in words (builder/util/progress.h)
};

// Whether a run's drafts fail their checks too often to go on from: every draft written failed,
// or more than `max_fail_share` of them.
bool too_many_failed(const DraftReport& report, double max_fail_share);

DraftReport run_drafts(const DraftOptions& options);

struct CheckStageReport {
  int64_t versions = 0, passed = 0, changed = 0;
};
// Re-runs the checks on every item's current version (after a rules change or a correction).
CheckStageReport run_check_stage(const DraftOptions& options);

}  // namespace covlm
