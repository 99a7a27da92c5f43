// Benchmark: generate a full-scale synthetic V2X-Seq-SPD tree (95 sequences of about
// 182 vehicle frames, images at key frames only) and read it; print generation time, read time
// (1 and 2 threads) and peak memory, one figure per line.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>

#include "bench/bench_common.h"
#include "builder/spd/reader.h"
#include "builder/synth/tree.h"

int main(int argc, char** argv) {
  CLI::App app{"Full-scale generation and read benchmark"};
  std::string out = "/tmp/covlm-bench-spd";
  int sequences = 95, frames = 182, threads = 0;
  bool reuse = false;
  app.add_option("--out", out, "where to write the tree (replaced unless --reuse)");
  app.add_option("--sequences", sequences);
  app.add_option("--frames", frames, "vehicle frames per sequence");
  app.add_option("--threads", threads, "generator threads (0: all cores)");
  app.add_flag("--reuse", reuse, "read an existing tree at --out instead of generating");
  CLI11_PARSE(app, argc, argv);
  namespace fs = std::filesystem;
  using covlm::bench::run_in_child;

  if (!reuse || !fs::exists(fs::path(out) / "V2X-Seq-SPD")) {
    covlm::synth::SynthOptions o;
    o.seed = 2026;
    o.sequences = sequences;
    o.frames = frames;
    o.images = covlm::synth::ImageMode::KeyFrames;
    o.threads = threads;
    o.force = true;
    const auto gen = run_in_child([&] {
      const auto s = covlm::synth::generate_tree(o, out);
      std::printf("tree: %d sequences, %zu vehicle frames, %zu roadside frames, %zu pairs, %zu images, "
                  "%zu cooperative labels, roadside-only share %.1f%%\n",
                  s.sequences, s.vehicle_frames, s.infra_frames, s.pairs, s.images, s.coop_labels,
                  100.0 * s.roadside_only_share);
      return 0;
    });
    if (gen.exit_code != 0) return gen.exit_code;
    std::printf("generation_seconds: %.1f\n", gen.seconds);
    std::printf("generation_peak_mib: %.0f\n", gen.peak_mib);
  }
  const fs::path root = fs::path(out) / "V2X-Seq-SPD";
  // A first read warms the page cache, as every later reader of the tree will find it.
  run_in_child([&] { covlm::spd::read_dataset(root, {}); return 0; });
  for (int t : {1, 2}) {
    const auto r = run_in_child([&] {
      covlm::spd::ReadOptions ro;
      ro.threads = t;
      const auto ds = covlm::spd::read_dataset(root, ro);
      std::printf("read: %zu vehicle frames, %zu roadside frames, %zu pairs, %zu problems\n", ds.vehicle.size(),
                  ds.infra.size(), ds.coop.size(), ds.problems.size());
      return 0;
    });
    std::printf("read_seconds_%dthread%s: %.2f\n", t, t == 1 ? "" : "s", r.seconds);
    std::printf("read_peak_mib_%dthread%s: %.0f\n", t, t == 1 ? "" : "s", r.peak_mib);
  }
  return 0;
}
