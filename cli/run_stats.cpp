#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>

#include "builder/synth/truth.h"
#include "cli/commands.h"
#include "db/stats.h"

namespace covlm::cli {
namespace {

// The generator's ground truth as the motion table reads it. `dir` is the ground-truth folder
// or the folder `covlm synth --out` wrote (the tree and ground-truth/ side by side).
std::vector<db::TruthMotion> load_truth_motion(const std::filesystem::path& dir) {
  const auto gt = std::filesystem::is_directory(dir / "ground-truth") ? dir / "ground-truth" : dir;
  const synth::Truth truth = synth::load_truth(gt);
  std::vector<db::TruthMotion> out;
  out.reserve(truth.objects.size());
  for (const auto& t : truth.objects)
    if (t.labelled) out.push_back({t.vehicle_frame, t.token, t.behaviour, t.behaviour_stable && !t.near_track_end});
  return out;
}

}  // namespace

int RunStats(int argc, char** argv) {
  CLI::App app{"Print the benchmark figures of a work database.", "covlm stats"};
  std::string work, truth;
  bool as_json = false, failures = false;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_flag("--json", as_json, "print JSON instead of text (with --failures: JSON Lines)");
  app.add_flag("--failures", failures,
               "list every failed check of the current versions, in the words the re-ask prompt used");
  app.add_option("--truth", truth,
                 "a synthetic tree's ground truth (ground-truth/, or the folder covlm synth wrote): also print the "
                 "motion states against the scripted behaviour")
      ->check(CLI::ExistingDirectory);
  CLI11_PARSE(app, argc, argv);
  if (failures && !truth.empty()) {
    std::fprintf(stderr, "covlm stats: --failures and --truth do not go together\n");
    return 2;
  }
  db::WorkDb wdb(work, db::Connection::ReadOnly{});
  if (failures) {
    std::printf("%s", db::format_check_failures(wdb, as_json).c_str());
    return 0;
  }
  auto st = db::rule_layer_stats(wdb);
  std::string motion_text;
  if (!truth.empty()) {
    const auto table = db::motion_confusion(wdb, load_truth_motion(truth));
    st["motion_against_truth"] = table;
    motion_text = db::format_motion_confusion(table);
  }
  if (as_json) std::printf("%s\n", st.dump(2).c_str());
  else std::printf("%s%s", db::format_rule_layer_stats(st).c_str(), motion_text.c_str());
  return 0;
}

}  // namespace covlm::cli
