#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <map>

#include "cli/commands.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "exports/l1_files.h"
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
  app.add_flag("--cdqa-all-frames", o.cdqa_eval_all_frames, "CDQA evaluation on every key frame, not only CP examples");
  app.add_option("--layers", layers, "L1: only the L1 files (the public loader's l1_perception/, l1_motion_refined/)");
  CLI11_PARSE(app, argc, argv);

  if (layers == "L1") {
    std::filesystem::create_directories(o.out);
    db::WorkDb wdb(o.work_db);
    const auto r = exports::write_l1_files(wdb, o.out);
    std::printf("wrote %d files for %d frames under %s (l1_perception/, l1_motion_refined/)\n", r.files, r.frames,
                o.out.string().c_str());
    return 0;
  }
  if (!layers.empty()) throw CLI::ValidationError("--layers", "only L1 can be exported alone");

  std::map<std::string, std::string> status;
  {
    db::WorkDb wdb(o.work_db);
    for (const auto& s : db::item_statuses(wdb.conn())) status[s.item_id] = s.status == "pass" ? "pass"
                                                                           : s.status == "pending" ? "pending"
                                                                                                   : "reject";
  }
  o.review_status = [&status](const db::ItemVersion& v) {
    auto it = status.find(v.item_id);
    return it == status.end() ? std::string("pending") : it->second;
  };
  const exports::ReleaseReport r = exports::write_release(o);
  for (const auto& w : r.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  std::printf("release %s: %d frames, %d CP examples; exported L2 %d, L3 %d records, L4 %d (%d left out by review, "
              "%d undrafted%s); index %d rows (%d CP examples left out, reasons in manifest.json); %d files, "
              "%.1f MB, %.2f s\n",
              r.out.string().c_str(), r.frames, r.cp_examples, r.l2, r.l3, r.l4, r.skipped_by_status, r.undrafted,
              o.include_pending ? "; pending items included and marked" : "", r.index_rows, r.left_out, r.files,
              static_cast<double>(r.bytes) / 1e6, r.seconds);
  return 0;
}

}  // namespace covlm::cli
