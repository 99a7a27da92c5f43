// `covlm eval run`: a model on a release task through an OpenAI-compatible server, scored by the
// release's evaluators (eval/run/eval_run.h). `covlm eval report`: the paper's tables and
// figures for one or more runs side by side (eval/run/eval_report.h).
#include <CLI/CLI.hpp>

#include <cstdio>

#include "cli/client_options.h"
#include "cli/commands.h"
#include "cli/options.h"
#include "eval/answer_normalize.h"
#include "eval/run/eval_report.h"
#include "eval/run/eval_run.h"
#include "builder/vlm/affinity.h"

namespace covlm::cli {

int RunEvalModel(int argc, char** argv) {
  CLI::App app{"Run a VLM on a release's CDQA bundles or CP prompts, store its answers (resumable) and score them.",
               "covlm eval run"};
  evalrun::RunOptions o;
  vlm::ClientConfig& c = o.client;
  std::string task, release, out, spd;
  bool skip_preflight = false;
  app.add_option("--release", release, "release folder")->required()->check(CLI::ExistingDirectory);
  app.add_option("--task", task, "cdqa or cp")->required()->check(CLI::IsMember({"cdqa", "cp"}));
  app.add_option("--out", out, "run folder (created; an existing run of the same task, model and release resumes)")
      ->required();
  app.add_option("--spd", spd, "V2X-Seq-SPD root the CP prompts' camera paths point into (cp)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--conditions", o.conditions, "comma-separated: valid, ego_only, blank, shuffled (default: all four)")
      ->delimiter(',');
  app.add_option("--limit", o.limit, "only the first N frames of the prompts file (scored over those frames)")
      ->check(Finite(0, 1e12));
  app.add_option("--split", o.split, "split to run and score (\"\" for all)")->capture_default_str();
  app.add_option("--model", c.model, "served model name")->required();
  add_client_options(app, c, kServerOptions | kTransportOptions | kSeedOption | kExtraBodyOption);
  app.add_option("--image-budget", o.image_pixel_budget,
                 "pixels per image sent (default: each prompt's image_pixel_budget, the paper's; a smaller one "
                 "shrinks request bodies a server refuses as too large)")
      ->check(Finite(1024, 1e9));
  app.add_flag("--allow-modified-release", o.allow_modified_release,
               "run even when release files differ from their SHA-256 in manifest.json (run.json then records the "
               "files' actual hashes)");
  app.add_flag_callback("--no-prefix-affinity", [&c] { c.prefix_affinity = false; },
                        "send each request to the least busy server, not to the one holding its first image");
  app.add_option("--encode-threads", o.encode_threads, "threads encoding images ahead of the requests (0: one per core)")
      ->capture_default_str()->check(Finite(0, 64));
  app.add_flag("--skip-preflight", skip_preflight, "do not check GET /v1/models first");
  CLI11_PARSE(app, argc, argv);
  o.task = evalrun::parse_task(task);
  o.release = release;
  o.out = out;
  o.spd_root = spd;
  o.preflight = !skip_preflight;
  if (c.base_urls.empty()) c.base_urls = {"http://127.0.0.1:8000"};
  try {
    const evalrun::RunReport r = evalrun::run_model_eval(o);
    std::fprintf(stderr,
                 "eval run %s: %lld request(s): %lld stored before, %lld sent (%lld failed), %lld not started; "
                 "%zu image(s): %zu sent as they are, %zu encoding(s); %.1f s\neval run %s: this invocation: %s\n",
                 task.c_str(), static_cast<long long>(r.requests), static_cast<long long>(r.stored),
                 static_cast<long long>(r.sent), static_cast<long long>(r.failed), static_cast<long long>(r.not_started),
                 r.source_images, r.images_sent_as_is, r.image_encodings, r.seconds, task.c_str(), r.summary.c_str());
    if (r.answered < r.requests)
      std::fprintf(stderr, "eval run %s: INCOMPLETE: %lld of %lld request(s) have an answer; the scores count the rest "
                   "as missing (wrong)\n", task.c_str(), static_cast<long long>(r.answered), static_cast<long long>(r.requests));
    if (const std::string prefix = vlm::describe_prefix(r.prefix); !prefix.empty())
      std::fprintf(stderr, "eval run %s: %s\n", task.c_str(), prefix.c_str());
    std::fwrite(r.markdown.data(), 1, r.markdown.size(), stdout);
    if (!r.gave_up.empty()) {
      std::fprintf(stderr, "eval run: gave up (%s); rerun the same command to ask for the rest\n", r.gave_up.c_str());
      return 3;
    }
    return r.failed > 0 ? 4 : 0;
  } catch (const eval::InputError& e) {
    std::fprintf(stderr, "covlm eval run: %zu problem(s) in the input:\n", e.problems.size());
    for (size_t i = 0; i < e.problems.size() && i < 50; ++i)
      std::fprintf(stderr, "  %s\n", eval::describe(e.problems[i]).c_str());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covlm eval run: %s\n", e.what());
    return 1;
  }
}

int RunEvalReport(int argc, char** argv) {
  CLI::App app{"The paper's CDQA and CP tables for one or more runs side by side (Markdown, JSON, PNG figures).",
               "covlm eval report"};
  std::vector<std::string> runs;
  std::string out;
  app.add_option("runs", runs, "run folders (covlm eval run --out)")->required()->check(CLI::ExistingDirectory);
  app.add_option("--out", out, "report folder (report.md, report.json, figures/)")->required();
  CLI11_PARSE(app, argc, argv);
  try {
    std::vector<std::filesystem::path> dirs(runs.begin(), runs.end());
    const evalrun::ReportFiles r = evalrun::write_report(dirs, out);
    std::fwrite(r.markdown.data(), 1, r.markdown.size(), stdout);
    for (const auto& f : r.figures) std::fprintf(stderr, "figure %s\n", f.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covlm eval report: %s\n", e.what());
    return 1;
  }
}

}  // namespace covlm::cli
