// Benchmark: the four rule stages on a (full-scale) generated tree: total and
// per-stage time and peak memory, then a second run that finds every stage done. The map time is
// rules-v3's map rule: finding, reading and indexing the intersections' maps.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>

#include "bench/bench_common.h"
#include "builder/build.h"

int main(int argc, char** argv) {
  CLI::App app{"Rule-stage benchmark"};
  std::string spd, work = "/tmp/covlm-bench-build.db", rules;
  int threads = 0;
  app.add_option("--spd", spd, "V2X-Seq-SPD root (e.g. from bench_spd)")->required();
  app.add_option("--work", work, "work database (replaced)");
  app.add_option("--threads", threads);
  app.add_option("--rules", rules, "rules file (default: the default rules)");
  CLI11_PARSE(app, argc, argv);
  namespace fs = std::filesystem;
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(work + suffix);
  for (int pass = 1; pass <= 2; ++pass) {
    const auto r = covlm::bench::run_in_child([&] {
      covlm::BuildOptions o;
      o.spd_root = spd;
      o.work_db = work;
      o.threads = threads;
      o.rules_file = rules;
      o.log = nullptr;
      const auto rep = covlm::run_build(o);
      std::printf("pass %d: read_seconds: %.2f\n", pass, rep.read_seconds);
      std::printf("pass %d: map_seconds: %.2f\n", pass, rep.map_seconds);
      for (const auto& s : rep.stages)
        std::printf("pass %d: stage_%s_seconds: %.2f (%d sequences run, %d skipped, %d frames)\n", pass,
                    s.stage.c_str(), s.seconds, s.sequences_run, s.sequences_skipped, s.frames);
      return 0;
    });
    std::printf("pass %d: total_seconds: %.2f\n", pass, r.seconds);
    std::printf("pass %d: peak_mib: %.0f\n", pass, r.peak_mib);
    if (r.exit_code != 0) return r.exit_code;
  }
  return 0;
}
