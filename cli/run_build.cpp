#include <CLI/CLI.hpp>

#include <cstdio>
#include <sstream>

#include "builder/build.h"
#include "cli/commands.h"

namespace covlm::cli {

int RunBuild(int argc, char** argv) {
  CLI::App app{"Fill the work database with the rule layers: key frames, L1 evidence, planning targets, CDQA.",
               "covlm build"};
  BuildOptions o;
  std::string stages = "keyframes,evidence,planning,cdqa";
  app.add_option("--spd", o.spd_root, "V2X-Seq-SPD root (holds vehicle-side/, infrastructure-side/, cooperative/)")
      ->required()->check(CLI::ExistingDirectory);
  app.add_option("--work", o.work_db, "work database (SQLite; created if missing)")->required();
  app.add_option("--stages", stages, "comma-separated stages to run, in data-flow order");
  app.add_option("--split-file", o.split_file, "sequence split (default: the official V2X-Seq-SPD split)")
      ->check(CLI::ExistingFile);
  app.add_option("--rules", o.rules_file, "rules file (default: templates/rules-v1.json)")->check(CLI::ExistingFile);
  app.add_option("--templates", o.templates_dir, "templates folder (default: the toolkit's)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--threads", o.threads, "worker threads (0: one per core); results do not depend on it");
  app.add_flag("--allow-problems", o.allow_problems, "build even when the reader reports problems");
  CLI11_PARSE(app, argc, argv);
  o.stages.clear();
  std::stringstream ss(stages);
  for (std::string s; std::getline(ss, s, ',');)
    if (!s.empty()) o.stages.push_back(s);

  const BuildReport r = run_build(o);
  if (!r.problems.empty())
    std::fprintf(stderr, "built with %zu reader problem(s) allowed (covlm inspect lists them)\n", r.problems.size());
  double total = r.read_seconds;
  for (const auto& s : r.stages) total += s.seconds;
  std::printf("work database %s: %d sequence(s) dropped (not in train/val); total %.2f s\n",
              o.work_db.string().c_str(), r.dropped_sequences, total);
  return 0;
}

}  // namespace covlm::cli
