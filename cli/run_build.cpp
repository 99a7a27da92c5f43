#include <CLI/CLI.hpp>

#include <cstdio>
#include <sstream>

#include "builder/build.h"
#include "cli/client_options.h"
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
  app.add_option("--rules", o.rules_file, "rules file (default: templates/rules-v3.json; rules-v1.json and rules-v2.json stay loadable)")->check(CLI::ExistingFile);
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
  g->add_option("--model", c.model, "served model name, e.g. Qwen/Qwen3-VL-32B-Instruct");
  add_client_options(*g, c, kServerOptions | kTransportOptions | kSamplingOptions | kExtraBodyOption);
  g->add_flag_callback("--no-prefix-affinity", [&c] { c.prefix_affinity = false; },
                       "send each request to the least busy server, not to the one holding its frame's images");
  g->add_option("--image-budget", o.drafts.image_pixel_budget, "pixels per image sent (sides multiples of 32)")
      ->capture_default_str()->check(Finite(1024, 1e9));
  g->add_option("--max-attempts", o.drafts.max_attempts, "attempts per item when a draft fails a check")
      ->capture_default_str()->check(Finite(1, 100));
  g->add_option("--max-fail-share", o.drafts.max_fail_share,
                "the share of this run's drafts that may fail their checks; above it (or when every draft fails) "
                "the run exits 5 after storing everything")
      ->capture_default_str()->check(Finite(0, 1));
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
  if (!r.drafts) return 0;
  const DraftReport& d = *r.drafts;
  std::printf("drafts: %s\n", d.summary.c_str());
  if (!d.gave_up.empty()) {
    std::printf("drafting stopped early: %s\n%lld item(s) have no draft yet (%lld not started); what arrived is stored: "
                "run the same command again when a server answers\n",
                d.gave_up.c_str(), static_cast<long long>(d.no_draft + d.blocked + d.not_started),
                static_cast<long long>(d.not_started));
    return 3;
  }
  if (d.waiting_for_failed_l2 > 0)
    std::printf("%lld L3/L4 item(s) were not asked: their frame's L2 failed its checks (covlm stats --work %s --failures "
                "lists why; a reviewer's correction or regeneration of those L2 lets a rerun ask them)\n",
                static_cast<long long>(d.waiting_for_failed_l2), o.work_db.string().c_str());
  if (too_many_failed(d, o.drafts.max_fail_share)) {
    std::printf("drafting failed: %lld of %lld draft(s) written fail their checks (more than --max-fail-share %g); "
                "everything is stored: look at covlm stats --work %s --failures before asking for more\n",
                static_cast<long long>(d.kept_with_failures), static_cast<long long>(d.drafted), o.drafts.max_fail_share,
                o.work_db.string().c_str());
    return 5;
  }
  if (d.no_draft + d.blocked + d.not_started > 0) {
    std::printf("%lld item(s) have no draft yet; run the same command again to retry them\n",
                static_cast<long long>(d.no_draft + d.blocked + d.not_started));
    return 3;
  }
  return 0;
}

}  // namespace covlm::cli
