// The files of a run folder (eval_run.h): the raw answers, the predictions in the evaluators'
// formats, the scores, and run.json with the run's provenance; and reading them back for
// `covlm eval report`.
#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "db/sqlite.h"
#include "eval/run/eval_run.h"

namespace covlm::evalrun {

struct AskedPrompt {
  std::string sample_id, condition, request_key, split, token;
};

// What a run asked and under which settings: enough to write every file of the folder.
struct RunRecord {
  Task task = Task::Cdqa;
  std::filesystem::path release, out, prompts_file;
  std::string split, model, manifest_sha256, release_toolkit;
  std::vector<std::string> frames;  // the frames asked about
  bool limited = false;             // --limit: scored over `frames` only
  nlohmann::json decoding, params;
  int64_t image_budget = 0;  // --image-budget (0: the prompts' own)
  // Release files read whose SHA-256 is not manifest.json's ({path, manifest_sha256, sha256});
  // empty unless --allow-modified-release.
  nlohmann::json modified_files = nlohmann::json::array();
  std::vector<AskedPrompt> asked;
};

// Writes answers.jsonl and predictions.jsonl from the run database's answers to `asked`, scores
// the predictions file with the release's evaluator, writes scores.json and scores.md, and
// fills rep.scores, rep.markdown and rep.served_models. Each file is written whole or not at all.
void finish_run(const RunRecord& record, db::Connection& run_db, RunReport& rep);
void write_run_json(const RunRecord& record, const RunReport& rep);

// Writes `text` to `path` through a temporary file and a rename.
void write_file_atomic(const std::filesystem::path& path, const std::string& text);

// A finished run as `covlm eval report` reads it: run.json and scores.json. Throws
// std::runtime_error naming the file and field.
struct RunSummary {
  std::filesystem::path dir;
  std::string task;        // cdqa | cp
  std::string model;       // asked for
  std::string label;       // the served model (or the model asked for), what tables show
  nlohmann::json run;      // run.json
  nlohmann::json scores;   // scores.json "report"
  // Requests of the run with a usable answer, and all of them (from answers.jsonl); a run with
  // fewer answered than asked is incomplete.
  int64_t answered = 0, asked = 0;
};
RunSummary read_run(const std::filesystem::path& dir);

}  // namespace covlm::evalrun
