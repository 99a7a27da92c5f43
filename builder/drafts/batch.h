// Drafting through an offline batch engine (docs/batch-drafting.md): the drafts stage's pending
// requests written as OpenAI batch JSONL (vLLM `run-batch`, hosted batch APIs), and the
// engine's output files read back into the work database through the same request cache,
// checks and re-asks as the online drafter. A whole drafting pass is a few rounds of
// export, run, import, until an export has nothing left to ask.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "builder/drafts/drafting.h"

namespace covlm::drafts {

inline constexpr const char* kBatchFormat = "covlm-batch-v1";
inline constexpr const char* kBatchUrl = "/v1/chat/completions";

struct BatchExportOptions {
  // The http drafter's options that shape a request (model, sampling, extra body, image budget,
  // attempts, layers, prompts, rules); recorded in the work database for import-batch.
  DraftOptions drafts;
  std::filesystem::path out_dir;  // created; must not exist or be empty
  int64_t shard_size = 500;       // requests per JSONL file
};

struct BatchShard {
  std::string file;  // name inside out_dir
  int64_t requests = 0, bytes = 0;
  std::string sha256;
};

struct BatchExportReport {
  int64_t requests = 0, l2 = 0, l3 = 0, l4 = 0;
  std::vector<BatchShard> shards;
  DraftReport drafts;  // the walk: cache replays, checks of replayed answers, blocked items
  int64_t images_from_store = 0;  // read from the encoded-image cache (drafts.image_encodings: encoded now)
  int64_t images_rewritten = 0;   // cache files ignored (cut short, another encoder version) and encoded again
  std::filesystem::path manifest;
  double seconds = 0;
};

BatchExportReport export_batch(const BatchExportOptions& options);

struct BatchImportOptions {
  std::filesystem::path work_db;
  std::filesystem::path spd_root;               // empty: the root recorded in the work database
  std::vector<std::filesystem::path> inputs;    // output / error JSONL files, or folders of them
  int print_problems = 20;                      // unknown, duplicate, malformed lines printed
  FILE* log = stderr;
};

struct BatchImportReport {
  int64_t files = 0, lines = 0;
  int64_t imported = 0;          // answers stored (each as the online client's result)
  int64_t answer_errors = 0;     // of those, error lines (HTTP error, batch error): asked again next round
  int64_t already_imported = 0;  // lines whose answer the cache already holds (an import run twice)
  int64_t unknown = 0;           // custom_ids no pending request has
  int64_t duplicates = 0;        // a custom_id seen before in this import
  int64_t malformed = 0;         // not JSON, no custom_id, neither response nor error (a cut last line)
  int64_t skipped_input_files = 0;  // request files (method/url/body lines) found among the inputs
  std::vector<std::string> problems;  // "FILE:LINE: what" for the lines above, all of them
  DraftReport drafts;                 // versions written, checks, re-asks; batch_pending = next round
  double seconds = 0;
};

BatchImportReport import_batch(const BatchImportOptions& options);

// The request options export-batch recorded in the work database (import-batch drafts with
// them); throws when there are none.
DraftOptions recorded_batch_options(const std::filesystem::path& work_db);

}  // namespace covlm::drafts
