#include <CLI/CLI.hpp>

#include <cstdio>
#include <sstream>

#include "builder/build.h"
#include "cli/commands.h"
#include "cli/options.h"
#include "db/work_db.h"

namespace covlm::cli {
namespace {

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');)
    if (!x.empty()) out.push_back(x);
  return out;
}

}  // namespace

int RunBuild(int argc, char** argv) {
  CLI::App app{"Fill the work database: key frames, L1 evidence, planning targets, CDQA, then the drafts "
               "(L2/L3/L4, over HTTP or offline) and their checks.",
               "covlm build"};
  BuildOptions o;
  std::string stages, layers = "L2,L3,L4";
  bool skip_preflight = false;
  vlm::ClientConfig& c = o.drafts.client;
  c.base_urls.clear();
  app.add_option("--spd", o.spd_root,
                 "V2X-Seq-SPD root (holds vehicle-side/, infrastructure-side/, cooperative/); default for the "
                 "drafts and checks stages: the root recorded in the work database")
      ->check(CLI::ExistingDirectory);
  app.add_option("--work", o.work_db, "work database (SQLite; created if missing)")->required();
  app.add_option("--stages", stages,
                 "comma-separated stages, in data-flow order: keyframes, evidence, planning, cdqa, drafts, checks "
                 "(default: the rule stages; with --drafter, all six)");
  app.add_option("--split-file", o.split_file, "sequence split (default: the official V2X-Seq-SPD split)")
      ->check(CLI::ExistingFile);
  app.add_option("--rules", o.rules_file, "rules file (default: templates/rules-v2.json)")->check(CLI::ExistingFile);
  app.add_option("--templates", o.templates_dir, "templates folder (default: the toolkit's)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--threads", o.threads, "worker threads (0: one per core); results do not depend on it")
      ->check(Threads());
  add_read_options(app, o.read);
  app.add_flag("--allow-problems", o.allow_problems,
               "build without the frames the reader reports problems for (listed, and recorded in the database)");
  app.add_flag("--wait", o.wait, "wait for another build of the same work database to finish instead of refusing");

  auto* g = app.add_option_group("Drafting", "the drafts stage (docs/drafting.md)");
  auto* drafter = g->add_option("--drafter", o.drafts.drafter, "http (a Qwen3-VL server) or offline (composed from the records)")
                      ->check(CLI::IsMember({"http", "offline"}));
  g->add_option("--prompts", o.drafts.prompts_file, "prompts file (default: templates/draft-prompts-v1.json)")
      ->check(CLI::ExistingFile);
  g->add_option("--layers", layers, "layers to draft (default: L2,L3,L4)");
  g->add_option("--vlm-url", c.base_urls, "server base URL, repeatable (requests go to the least busy); default http://127.0.0.1:8000");
  g->add_option("--model", c.model, "served model name, e.g. Qwen/Qwen3-VL-32B-Instruct");
  g->add_option("--api-key-env", c.api_key_env, "NAME of the environment variable holding the API key (the key itself is never logged or stored)");
  g->add_option("--max-in-flight", c.max_in_flight, "requests in flight over all servers")
      ->capture_default_str()->check(Finite(1, 4096));
  g->add_option("--max-in-flight-per-server", c.max_in_flight_per_endpoint, "requests in flight per server")
      ->capture_default_str()->check(Finite(1, 4096));
  g->add_option("--connect-timeout", c.connect_timeout_s, "seconds")->capture_default_str()->check(Finite(0.001, 86400));
  g->add_option("--timeout", c.total_timeout_s, "seconds per attempt, connect to last byte")
      ->capture_default_str()->check(Finite(0.001, 86400));
  g->add_option("--retries", c.max_retries, "retries for 429, 5xx and dropped connections")
      ->capture_default_str()->check(Finite(0, 1000));
  g->add_option("--max-tokens", c.max_tokens, "max_tokens per request")->capture_default_str()->check(Finite(1, 1e6));
  g->add_option("--seed", c.seed, "sampling seed (temperature is 0)")->capture_default_str();
  g->add_option("--image-budget", o.drafts.image_pixel_budget, "pixels per image sent (sides multiples of 32)")
      ->capture_default_str()->check(Finite(1024, 1e9));
  g->add_option("--max-attempts", o.drafts.max_attempts, "attempts per item when a draft fails a check")
      ->capture_default_str()->check(Finite(1, 100));
  g->add_option("--temperature", c.temperature, "sampling temperature")->capture_default_str()->check(Finite(0, 10));
  g->add_option("--extra-body", c.extra_body,
                "JSON object merged into every request body, e.g. '{\"repetition_penalty\": 1.05}' or vLLM's "
                "chat_template_kwargs (it may not set model or messages)");
  g->add_option("--give-up-after", c.give_up_after_s,
                "seconds: when every server has failed this long, stop, keep what arrived and exit 3 (0: never)")
      ->capture_default_str()->check(Finite(0, 1e7));
  g->add_flag("--skip-preflight", skip_preflight, "do not check GET /v1/models on each server before drafting (for servers without the route)");
  g->add_flag("--refresh", o.drafts.refresh, "ask the server again even for cached requests");
  g->add_option("--limit", o.drafts.limit, "draft at most this many items in this run")->check(Finite(0, 1e12));
  CLI11_PARSE(app, argc, argv);

  o.drafts.layers = drafted_layer_list(layers, "--layers");
  o.drafts.preflight = !skip_preflight;
  if (!stages.empty()) o.stages = split_list(stages);
  else if (drafter->count()) o.stages = {"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"};
  if (c.base_urls.empty()) c.base_urls = {"http://127.0.0.1:8000"};
  const bool drafts = std::find(o.stages.begin(), o.stages.end(), "drafts") != o.stages.end();
  if (drafts && !drafter->count())
    throw CLI::ValidationError("--drafter", "the drafts stage needs --drafter http or --drafter offline");
  if (drafts && o.drafts.drafter == "http" && c.model.empty())
    throw CLI::ValidationError("--model", "the http drafter needs the served model name");
  bool rule_stage = false;
  for (const auto& s : o.stages) rule_stage |= s != "drafts" && s != "checks";
  if (o.spd_root.empty()) {
    if (rule_stage) throw CLI::ValidationError("--spd", "the rule stages need the dataset root");
    if (std::filesystem::exists(o.work_db))
      if (auto root = db::WorkDb(o.work_db).meta("spd_root")) o.spd_root = *root;
  }

  const BuildReport r = run_build(o);
  if (!r.problems.empty())
    std::fprintf(stderr, "built with %zu reader problem(s) allowed (covlm inspect lists them)\n", r.problems.size());
  double total = r.read_seconds;
  for (const auto& s : r.stages) total += s.seconds;
  if (r.drafts) total += r.drafts->seconds;
  std::printf("work database %s: %d sequence(s) dropped (not in train/val); total %.2f s\n",
              o.work_db.string().c_str(), r.dropped_sequences, total);
  if (r.drafts && !r.drafts->gave_up.empty()) {
    std::printf("drafting stopped early: %s\n%lld item(s) have no draft yet (%lld not started); what arrived is stored: "
                "run the same command again when a server answers\n",
                r.drafts->gave_up.c_str(), static_cast<long long>(r.drafts->no_draft + r.drafts->blocked + r.drafts->not_started),
                static_cast<long long>(r.drafts->not_started));
    return 3;
  }
  if (r.drafts && r.drafts->no_draft + r.drafts->blocked > 0) {
    std::printf("%lld item(s) have no draft yet; run the same command again to retry them\n",
                static_cast<long long>(r.drafts->no_draft + r.drafts->blocked));
    return 3;
  }
  return 0;
}

}  // namespace covlm::cli
