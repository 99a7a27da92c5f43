// covlm drafts export-batch / import-batch: drafting through an offline batch engine
// (docs/batch-drafting.md).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <sstream>

#include "builder/drafts/batch.h"
#include "cli/client_options.h"
#include "cli/commands.h"
#include "cli/dispatch.h"
#include "cli/options.h"
#include "db/work_db.h"

namespace covlm::cli {
namespace {

int ExportBatch(int argc, char** argv) {
  CLI::App app{"Write the drafts stage's pending requests as OpenAI batch JSONL files (vLLM run-batch, hosted "
               "batch APIs) with a manifest. The request options are recorded in the work database for "
               "import-batch; without --model the recorded ones are used again.",
               "covlm drafts export-batch"};
  drafts::BatchExportOptions o;
  std::filesystem::path work;
  std::string layers;
  DraftOptions& d = o.drafts;
  vlm::ClientConfig& c = d.client;
  app.add_option("--work", work, "work database (the rule stages built)")->required()->check(CLI::ExistingFile);
  app.add_option("--out", o.out_dir, "folder to write (must not exist, or be empty)")->required();
  app.add_option("--shard-size", o.shard_size, "requests per JSONL file")->capture_default_str()->check(Finite(1, 1e7));
  app.add_option("--spd", d.spd_root, "V2X-Seq-SPD root (default: the root recorded in the work database)")
      ->check(CLI::ExistingDirectory);
  auto* model = app.add_option("--model", c.model, "served model name, e.g. Qwen/Qwen3-VL-32B-Instruct");
  auto* g = app.add_option_group("Requests", "as covlm build --drafter http (with --model; default: the recorded ones)");
  g->add_option("--rules", d.rules_file, "rules file (default: templates/rules-v3.json; rules-v1.json and rules-v2.json stay loadable)")->check(CLI::ExistingFile);
  g->add_option("--prompts", d.prompts_file, "prompts file (default: templates/draft-prompts-v1.json)")->check(CLI::ExistingFile);
  g->add_option("--layers", layers, "layers to draft (default: L2,L3,L4)");
  add_client_options(*g, c, kSamplingOptions);
  g->add_option("--image-budget", d.image_pixel_budget, "pixels per image sent")->capture_default_str()->check(Finite(1024, 1e9));
  g->add_option("--max-attempts", d.max_attempts, "attempts per item when a draft fails a check")
      ->capture_default_str()->check(Finite(1, 100));
  add_client_options(*g, c, kExtraBodyOption);
  g->add_option("--limit", d.limit, "export at most this many items' requests")->check(Finite(0, 1e12));
  CLI11_PARSE(app, argc, argv);

  if (model->count() == 0) {
    if (g->count_all() > 0)
      throw CLI::ValidationError("--model", "request options without --model: give all of them (with --model) or none");
    if (!db::WorkDb(work).meta("batch_request_options"))
      throw CLI::ValidationError("--model", "the first export-batch of a work database needs --model (and the other "
                                            "request options); later rounds reuse the recorded ones");
    const int64_t limit = d.limit;
    d = drafts::recorded_batch_options(work);  // a later round asks as the first did
    d.limit = limit;
  } else {
    d.layers = drafted_layer_list(layers.empty() ? "L2,L3,L4" : layers, "--layers");
  }
  d.work_db = work;
  if (d.spd_root.empty())
    if (auto root = db::WorkDb(work).meta("spd_root")) d.spd_root = *root;

  const drafts::BatchExportReport r = drafts::export_batch(o);
  std::printf("export-batch: %lld request(s) (L2 %lld, L3 %lld, L4 %lld) in %zu file(s) under %s; %lld item(s) wait "
              "for their frame's L2 (next round), %lld for an L2 that failed its checks; %lld draft(s) written from "
              "answers already imported; %.1f s\n",
              static_cast<long long>(r.requests), static_cast<long long>(r.l2), static_cast<long long>(r.l3),
              static_cast<long long>(r.l4), r.shards.size(), o.out_dir.string().c_str(),
              static_cast<long long>(r.drafts.blocked), static_cast<long long>(r.drafts.waiting_for_failed_l2),
              static_cast<long long>(r.drafts.drafted), r.seconds);
  std::printf("export-batch: %s\n", r.drafts.summary.c_str());
  std::printf("export-batch: images: %zu encoded, %lld read from the encoded-image cache%s\n", r.drafts.image_encodings,
              static_cast<long long>(r.images_from_store),
              r.images_rewritten > 0 ? (" (" + std::to_string(r.images_rewritten) + " cache file(s) ignored and rewritten)").c_str() : "");
  if (r.requests == 0)
    std::printf(r.drafts.blocked + r.drafts.waiting_for_failed_l2 == 0
                    ? "nothing left to ask: drafting is complete\n"
                    : "nothing to ask, but items wait for an L2 description that failed its checks: see covlm stats "
                      "--failures\n");
  else
    std::printf("next: run each file through the engine (docs/batch-drafting.md), then covlm drafts import-batch --work %s OUTPUT...\n",
                work.string().c_str());
  return 0;
}

int ImportBatch(int argc, char** argv) {
  CLI::App app{"Read batch output (and error) JSONL files: each answer is matched by custom_id, stored in the "
               "request cache as an online answer, and checked; failed checks become the next export's re-asks. "
               "Running it again on the same files changes nothing.",
               "covlm drafts import-batch"};
  drafts::BatchImportOptions o;
  app.add_option("--work", o.work_db, "work database (the one export-batch wrote from)")->required()->check(CLI::ExistingFile);
  app.add_option("--spd", o.spd_root, "V2X-Seq-SPD root (default: the root recorded in the work database)")
      ->check(CLI::ExistingDirectory);
  app.add_option("inputs", o.inputs, "output / error JSONL files, or folders of them (given in round order)")->required();
  CLI11_PARSE(app, argc, argv);

  const drafts::BatchImportReport r = drafts::import_batch(o);
  if (static_cast<int>(r.problems.size()) > o.print_problems)
    std::fprintf(stderr, "import-batch: %zu more problem line(s) not printed\n", r.problems.size() - static_cast<size_t>(o.print_problems));
  std::printf("import-batch: %lld line(s) in %lld file(s): %lld answer(s) imported (%lld of them errors, asked again), "
              "%lld already imported, %lld unknown, %lld duplicate, %lld malformed\n",
              static_cast<long long>(r.lines), static_cast<long long>(r.files), static_cast<long long>(r.imported),
              static_cast<long long>(r.answer_errors), static_cast<long long>(r.already_imported),
              static_cast<long long>(r.unknown), static_cast<long long>(r.duplicates), static_cast<long long>(r.malformed));
  std::printf("drafts: %lld version(s) written (%lld passed, %lld kept with failures), %lld re-ask(s); these frames ask next round: %lld "
              "request(s) to export, %lld item(s) waiting for their frame's L2; %.1f s\n",
              static_cast<long long>(r.drafts.drafted), static_cast<long long>(r.drafts.passed),
              static_cast<long long>(r.drafts.kept_with_failures), static_cast<long long>(r.drafts.reasks),
              static_cast<long long>(r.drafts.batch_pending), static_cast<long long>(r.drafts.blocked), r.seconds);
  // Unknown or malformed lines are worth a non-zero status: a script should look at them.
  return r.unknown + r.malformed > 0 ? 4 : 0;
}

}  // namespace

int RunDrafts(int argc, char** argv) {
  static constexpr Subcommand kDraftsCommands[] = {
      {"export-batch", ExportBatch, "the pending drafting requests as OpenAI batch JSONL: --work W.db --out DIR [--shard-size N]"},
      {"import-batch", ImportBatch, "batch output JSONL back into the work database, checked: --work W.db OUTPUT.jsonl|DIR..."},
  };
  return dispatch("covlm drafts", "Drafting through OpenAI batch files (vLLM run-batch, hosted batch APIs).",
                  kDraftsCommands, argc, argv);
}

}  // namespace covlm::cli
