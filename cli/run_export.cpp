#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "cli/commands.h"
#include "exports/l1_files.h"

namespace covlm::cli {

int RunExport(int argc, char** argv) {
  CLI::App app{"Write release files from the work database.", "covlm export"};
  std::string work, out, layers = "L1";
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "release folder")->required();
  app.add_option("--layers", layers, "layers to write (so far: L1)");
  CLI11_PARSE(app, argc, argv);
  std::stringstream ss(layers);
  for (std::string l; std::getline(ss, l, ',');) {
    if (l != "L1") {
      std::fprintf(stderr, "covlm export: layer '%s' is not exported yet (available: L1)\n", l.c_str());
      return 2;
    }
  }
  std::filesystem::create_directories(out);
  db::WorkDb wdb(work);
  const auto r = exports::write_l1_files(wdb, out);
  std::printf("wrote %d files for %d frames under %s (l1_perception/, l1_motion_refined/)\n", r.files, r.frames,
              out.c_str());
  return 0;
}

}  // namespace covlm::cli
