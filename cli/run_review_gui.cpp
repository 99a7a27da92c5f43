// `covlm review` (the window) and `covlm review sheets` (offscreen PNG): both draw the same sheet.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>

#include "cli/review_hooks.h"
#include "db/work_db.h"
#include "review/sheet/sheet_source.h"
#include "review/window/review_window.h"

namespace covlm::cli {
namespace {

void add_filters(CLI::App& app, db::StatusFilter& f) {
  app.add_option("--layer", f.layer, "L2, L3 or L4")->check(CLI::IsMember({"L2", "L3", "L4"}));
  app.add_option("--split", f.split, "train or val")->check(CLI::IsMember({"train", "val"}));
  app.add_option("--status", f.status, db::review_status_names());
  app.add_option("--template", f.template_id, "an L3 template id");
  app.add_option("--sample", f.sample_id, "one frame's items");
}

}  // namespace

int RunReviewWindow(int argc, char** argv) {
  CLI::App app{"Open the review window: ego | roadside images with the referenced objects' boxes, the annotation, "
               "its checks. Keys: P pass, O pass over failing checks (a note), R reject (" +
                   db::issue_category_numbers() +
                   " categories, Enter), E edit, G regenerate, N/B next/back, J jump, Q quit. Subcommands: covlm "
                   "review --help.",
               "covlm review"};
  review::ReviewWindowOptions o;
  bool mine = false;
  app.add_option("--work", o.work_db, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--reviewer", o.reviewer, "your registered name")->required();
  app.add_flag("--new-reviewer", o.new_reviewer, "register --reviewer now (also a name close to a registered one)");
  app.add_option("--spd", o.spd_root, "dataset root (default: the one recorded in the work database)");
  add_filters(app, o.filter);
  app.add_flag("--mine", mine, "only items whose current version you have not judged");
  app.add_option("--item", o.item_ids, "review these items, in this order (repeatable)");
  app.add_flag("--audit", o.audit, "the blind audit: the items of the audit sample, first-pass versions");
  app.add_option("--audit-sample", o.audit_sample, "with --audit: the sample (default: the first drawn)");
  app.add_option("--width", o.width, "window width")->capture_default_str();
  app.add_option("--height", o.height, "window height")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (mine) o.filter.reviewer_pending = o.reviewer;
  return review::run_review_window(o);
}

int RunReviewSheets(int argc, char** argv) {
  CLI::App app{"Render review sheets offscreen (EGL) to PNG: one per item, named by item id, or one per frame with "
               "all its QA records.",
               "covlm review sheets"};
  review::SheetsOptions o;
  app.add_option("--work", o.work_db, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", o.out, "folder for the PNGs")->required();
  app.add_option("--spd", o.spd_root, "dataset root (default: the one recorded in the work database)");
  add_filters(app, o.filter);
  app.add_flag("--per-frame", o.per_frame, "one sheet per frame with all its QA records");
  app.add_flag("--raw-images", o.raw_images, "camera images with the reviewer's boxes instead of the model's annotated views");
  app.add_option("--width", o.width, "sheet width (at least " + std::to_string(review::kMinSheetWidth) + ")")
      ->capture_default_str();
  app.add_option("--height", o.height,
                 "page height (at least " + std::to_string(review::kMinSheetHeight) +
                     "); a sheet whose text or catalog needs more grows taller")
      ->capture_default_str();
  bool allow_missing = false;
  app.add_flag("--allow-missing-images", allow_missing,
               "exit 0 even when pictures are missing or unreadable (they are drawn as placeholders either way)");
  CLI11_PARSE(app, argc, argv);
  if (const std::string p = review::sheet_size_problem(o.width, o.height); !p.empty())
    throw CLI::ValidationError("--width/--height", p);
  o.log = stderr;
  const review::SheetsReport r = review::render_review_sheets(o);  // it logs progress and the summary
  if (r.sheets == 0) {
    std::fprintf(stderr, "covlm review sheets: no drafted item matches the filters; nothing written\n");
    return 1;
  }
  if (!r.bad_images.empty() && !allow_missing) {
    std::fprintf(stderr,
                 "covlm review sheets: %zu picture(s) missing or unreadable (drawn as placeholders, named above); "
                 "exit 6 (--allow-missing-images to accept them)\n",
                 r.bad_images.size());
    return 6;
  }
  return 0;
}

}  // namespace covlm::cli
