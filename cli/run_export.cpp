#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>

#include "cli/commands.h"
#include "db/work_db.h"
#include "exports/release.h"

namespace covlm::cli {

int RunExport(int argc, char** argv) {
  CLI::App app{"Write the benchmark release from the work database: L1-L4, splits, evaluation prompts and references, "
               "shuffled controls, templates, statistics and a manifest (docs/release.md). Only items whose current "
               "version passed review go in, unless --include-pending.",
               "covlm export"};
  exports::ReleaseOptions o;
  std::string layers;
  app.add_option("--work", o.work_db, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", o.out, "release folder")->required();
  app.add_flag("--include-pending", o.include_pending, "also export items nobody has reviewed yet, marked pending");
  app.add_flag("--force", o.force, "replace an existing release folder (after the new one is complete)");
  app.add_option("--dataset-prefix", o.dataset_prefix, "prefix of image paths (where the public code finds V2X-Seq-SPD)")
      ->capture_default_str();
  app.add_option("--release-prefix", o.release_prefix, "prefix of the release's own paths")->capture_default_str();
  app.add_option("--control-seed", o.control_seed, "seed of the shuffled-control assignment")->capture_default_str();
  app.add_option("--eval-split", o.eval_split, "frames of the evaluation prompts: val, train or all")
      ->check(CLI::IsMember({"val", "train", "all"}))->capture_default_str();
  app.add_option("--threads", o.threads, "workers drawing the annotated views (0: one per core)")->capture_default_str();
  app.add_flag("--cdqa-all-frames", o.cdqa_eval_all_frames, "CDQA evaluation on every key frame, not only CP examples");
  app.add_option("--layers", layers,
                 "L1: only the L1 files (l1_perception/, l1_motion_refined/), into a new release or, with --force, "
                 "replacing those folders of an existing one (its manifest is updated)")
      ->check(CLI::IsMember({"L1"}));
  CLI11_PARSE(app, argc, argv);

  if (layers == "L1") {
    o.layers = {"L1"};
    const exports::ReleaseReport r = exports::write_release(o);
    std::printf("release %s: wrote the L1 files of %d frames; manifest lists %d files\n", r.out.string().c_str(),
                r.frames, r.files);
    return 0;
  }

  // Read inside the release's snapshot, with the versions they judge.
  o.review_decisions = true;
  const exports::ReleaseReport r = exports::write_release(o);
  for (const auto& w : r.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  std::printf("release %s: %d frames, %d CP examples; exported L2 %d, L3 %d records, L4 %d (%d left out by review, "
              "%d undrafted%s); index %d rows (%d CP examples left out, reasons in manifest.json); %d files, "
              "%.1f MB, %.2f s\n",
              r.out.string().c_str(), r.frames, r.cp_examples, r.l2, r.l3, r.l4, r.skipped_by_status, r.undrafted,
              o.include_pending ? "; pending items included and marked" : "", r.index_rows, r.left_out, r.files,
              static_cast<double>(r.bytes) / 1e6, r.seconds);
  if (r.view_images > 0)
    std::printf("annotated views: %lld images from %lld decoded source JPEGs in %.2f s; %lld labels, %lld "
                "overlapping pairs, %lld without a place, %lld with leader lines\n",
                static_cast<long long>(r.view_images), static_cast<long long>(r.images_decoded), r.view_seconds,
                static_cast<long long>(r.view_labels), static_cast<long long>(r.view_label_overlaps),
                static_cast<long long>(r.view_labels_unplaced), static_cast<long long>(r.view_leader_lines));
  return 0;
}

}  // namespace covlm::cli
