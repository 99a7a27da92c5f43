#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>

#include "cli/commands.h"
#include "db/stats.h"

namespace covlm::cli {

int RunStats(int argc, char** argv) {
  CLI::App app{"Print the benchmark figures of a work database.", "covlm stats"};
  std::string work;
  bool as_json = false, failures = false;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_flag("--json", as_json, "print JSON instead of text (with --failures: JSON Lines)");
  app.add_flag("--failures", failures,
               "list every failed check of the current versions, in the words the re-ask prompt used");
  CLI11_PARSE(app, argc, argv);
  db::WorkDb wdb(work, db::Connection::ReadOnly{});
  if (failures) {
    std::printf("%s", db::format_check_failures(wdb, as_json).c_str());
    return 0;
  }
  const auto st = db::rule_layer_stats(wdb);
  if (as_json) std::printf("%s\n", st.dump(2).c_str());
  else std::printf("%s", db::format_rule_layer_stats(st).c_str());
  return 0;
}

}  // namespace covlm::cli
