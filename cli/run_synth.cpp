// covlm synth: writes a synthetic V2X-Seq-SPD tree and its ground truth (docs/synthetic-data.md).
#include <chrono>
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>

#include "builder/synth/tree.h"
#include "cli/commands.h"
#include "cli/options.h"

namespace covlm::cli {

int RunSynth(int argc, char** argv) {
  CLI::App app{"Write a synthetic V2X-Seq-SPD tree to DIR/V2X-Seq-SPD and its ground truth to DIR/ground-truth",
               "covlm synth"};
  synth::SynthOptions o;
  std::string out, images = "all", noise = "default", ego = "auto", conventions = "synthetic";
  app.add_option("--out", out, "output folder DIR (refused if it exists, unless --force)")->required();
  app.add_option("--seed", o.seed, "random seed; the same seed and options give the same bytes")->required();
  app.add_option("--sequences", o.sequences, "number of sequences (1..95)")->capture_default_str()->check(Finite(1, 95));
  app.add_option("--frames", o.frames, "vehicle frames per sequence, at 10 Hz")->capture_default_str()->check(Finite(1, 100000));
  app.add_option("--width", o.width, "image width in pixels")->capture_default_str()->check(Finite(16, 16384));
  app.add_option("--height", o.height, "image height in pixels")->capture_default_str()->check(Finite(16, 16384));
  app.add_option("--images", images, "which frames get JPEGs: all, keyframes or none")->capture_default_str();
  app.add_option("--noise", noise, "label and calibration noise: default or off")->capture_default_str();
  app.add_option("--threads", o.threads, "render workers (0: one per core); never changes the output")
      ->capture_default_str()->check(Threads());
  app.add_option("--ego-script", ego,
                 "force one ego script on every sequence: auto, straight, right-turn, left-turn, stop-and-go, lane-change")
      ->capture_default_str();
  app.add_option("--ego-speed", o.ego_speed, "speed of the straight script, m/s")->capture_default_str()->check(Finite(0, 60));
  app.add_option("--actors-min", o.actors_min, "fewest actors per sequence")->capture_default_str()->check(Finite(0, 1000));
  app.add_option("--actors-max", o.actors_max, "most actors per sequence")->capture_default_str()->check(Finite(0, 1000));
  app.add_flag("--no-roadside-only", o.no_roadside_only, "drop every actor only the roadside would see");
  app.add_flag("--single-frame-actor", o.single_frame_actor, "add one actor per sequence seen in a single frame");
  app.add_option("--conventions", conventions,
                 "file conventions: synthetic, or real (every convention of the authors' own files)")
      ->capture_default_str();
  app.add_flag("--force", o.force, "replace an existing DIR (only after a successful run)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  const auto im = synth::parse_image_mode(images);
  const auto nm = synth::parse_noise_mode(noise);
  const auto es = synth::parse_ego_script(ego);
  const auto cv = synth::parse_conventions(conventions);
  if (!im || !nm || !es || !cv) {
    std::fprintf(stderr, "covlm synth: bad --images, --noise, --ego-script or --conventions value\n");
    return 2;
  }
  o.conventions = *cv;
  o.images = *im;
  o.noise = *nm;
  o.ego_script = *es;

  const auto start = std::chrono::steady_clock::now();
  const synth::TreeSummary s = synth::generate_tree(o, out);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf(
      "covlm synth: wrote %s/V2X-Seq-SPD (ground truth in %s/ground-truth): %d sequences, %zu vehicle and "
      "%zu infrastructure frames, %zu cooperative pairs, %zu actors, %zu cooperative labels (%.1f per pair, "
      "%.1f%% roadside-only), %zu images, %zu point clouds, in %.1f s.\n",
      out.c_str(), out.c_str(), s.sequences, s.vehicle_frames, s.infra_frames, s.pairs, s.actors, s.coop_labels,
      s.pairs ? static_cast<double>(s.coop_labels) / static_cast<double>(s.pairs) : 0.0,
      100.0 * s.roadside_only_share, s.images, s.point_clouds, secs);
  return 0;
}

}  // namespace covlm::cli
