// `covlm eval run` (docs/evaluation.md): one model, one release task, end to end. Every CDQA
// bundle (per condition, with exactly the images that condition shows) or every CP prompt (per
// roadside-input control) goes to an OpenAI-compatible server through the toolkit's VLM client;
// each raw answer is committed to RUN/run.db as it arrives (so a killed run resumes without
// asking again), the predictions are written in the formats `covlm eval cdqa|cp` read, and the
// release's own evaluators score them.
//
// RUN/ holds: run.db (run_meta, request_cache, eval_answers), run.json (provenance: task, model
// asked for and served, release manifest hash, decoding, prompt version, toolkit version, counts),
// answers.jsonl (the raw answers), predictions.jsonl (CDQA: raw rows {sample_id, condition,
// response}; CP: the public structured rows), scores.json and scores.md (the evaluator's report).
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "builder/vlm/client.h"

namespace covlm::evalrun {

inline constexpr const char* kRunFormat = "covlm-eval-run-v1";
// The CDQA bundle rendered as one user message (cdqa_prompt.h); part of every request key.
inline constexpr const char* kCdqaRunPromptVersion = "cdqa-run-prompt-v1";

enum class Task { Cdqa, Cp };
const char* task_name(Task t);
Task parse_task(const std::string& name);  // std::invalid_argument for anything else

struct RunOptions {
  std::filesystem::path release;
  std::filesystem::path out;       // RUN/
  Task task = Task::Cdqa;
  vlm::ClientConfig client;        // servers, model, key variable, in-flight caps, retries
  std::filesystem::path spd_root;  // CP: the V2X-Seq-SPD root its camera paths point into
  std::vector<std::string> conditions;  // empty: all four
  int64_t limit = 0;               // the first N frames of the prompts file (0: every frame)
  std::string split = "val";       // what the evaluators score ("" for all)
  bool preflight = true;           // GET /v1/models on each server first
  int encode_threads = 0;          // image encoding ahead of the event loop (0: one per core)
  int64_t image_pixel_budget = 0;  // pixels per image sent (0: each prompt's image_pixel_budget, the paper's)
  // Run even when release files differ from manifest.json; run.json records their actual hashes.
  bool allow_modified_release = false;
  double progress_interval_s = 10;
  FILE* log = stderr;
};

struct RunReport {
  int64_t requests = 0;      // (frame, condition) pairs of this run
  int64_t stored = 0;        // answered by an earlier invocation: not asked again
  int64_t sent = 0;          // answered over HTTP now (any status)
  int64_t failed = 0;        // of those, no usable answer (http, transport, bad response)
  int64_t not_started = 0;   // the client gave up before these were answered
  int64_t answered = 0;      // requests of this run with a usable answer stored (now or before)
  std::string gave_up;       // why ("" when it did not)
  size_t image_encodings = 0;    // decoded, resized and encoded (a black frame once per size)
  size_t images_sent_as_is = 0;  // files already fit to send: their own bytes (the CDQA views)
  size_t source_images = 0;      // distinct (source file, budget) pairs the sent requests show
  double seconds = 0;
  // From the first request handed to the client to the last answer stored: the run less its
  // fixed start (reading the release, hashing its files, opening the run) and its scoring.
  double asking_seconds = 0;
  std::vector<std::string> served_models;  // what the server said answered
  std::vector<vlm::PrefixCounts> prefix;   // per server: requests, image prefills (the client's prefix report)
  nlohmann::json scores;     // the evaluator's JSON report
  std::string markdown;      // the evaluator's Markdown report
  std::string summary;       // the progress model's counts in words (builder/util/progress.h)
};

// Throws std::runtime_error naming the file and field for a bad release, or when RUN/ was
// started for another task, model, release or decoding; eval::InputError from the evaluators.
RunReport run_model_eval(const RunOptions& options);

}  // namespace covlm::evalrun
