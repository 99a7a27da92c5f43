// covlm inspect: read a V2X-Seq-SPD tree, print its summary and every problem found.
// Exit code: 0 no problems, 1 problems, 2 usage error.
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>

#include "builder/spd/reader.h"
#include "builder/spd/summary.h"
#include "cli/commands.h"
#include "cli/options.h"

namespace covlm::cli {

int RunInspect(int argc, char** argv) {
  CLI::App app{"Read a V2X-Seq-SPD tree; print its summary and every problem (file, field, what)",
               "covlm inspect"};
  std::string spd_dir;
  int threads = 0;
  bool as_json = false;
  spd::ReadOptions options;
  app.add_option("--spd", spd_dir, "root of the V2X-Seq-SPD tree")
      ->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--threads", threads, "reader threads (0: one per hardware thread)")
      ->check(Threads());
  add_read_options(app, options);
  app.add_flag("--json", as_json, "print one JSON document {summary, problems, read_seconds}");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);  // prints help or the error
    return rc == 0 ? 0 : 2;
  }
  options.threads = threads;

  const auto t0 = std::chrono::steady_clock::now();
  const spd::Dataset ds = spd::read_dataset(spd_dir, options);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const spd::Summary summary = spd::summarize(ds);

  if (as_json) {
    nlohmann::ordered_json j = nlohmann::ordered_json::object();
    j["summary"] = spd::to_json(summary);
    nlohmann::ordered_json problems = nlohmann::ordered_json::array();
    for (const auto& p : ds.problems)
      problems.push_back({{"file", p.file}, {"field", p.field}, {"message", p.message}});
    j["problems"] = std::move(problems);
    j["handled"] = spd::notes_json(ds);
    j["read_seconds"] = seconds;
    // Messages quote file contents; never let one odd byte abort the report.
    std::fputs(
        (j.dump(2, ' ', false, nlohmann::ordered_json::error_handler_t::replace) + "\n").c_str(),
        stdout);
  } else {
    std::fputs(spd::render_text(summary).c_str(), stdout);
    std::printf("\nread in %.3f s\n", seconds);
    std::fputs(spd::render_notes(ds).c_str(), stdout);
    std::printf("\n%zu problem%s\n", ds.problems.size(), ds.problems.size() == 1 ? "" : "s");
    for (const auto& p : ds.problems) std::printf("  %s\n", spd::to_string(p).c_str());
  }
  return ds.problems.empty() ? 0 : 1;
}

}  // namespace covlm::cli
