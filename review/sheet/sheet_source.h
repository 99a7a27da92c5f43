// Fills review sheets from the work database and the V2X-Seq-SPD tree: for an item, the paired
// images with the boxes of the objects it refers to (each side's matched label 2d_box), its
// annotation text per layer, the rule-computed fields, the current version's check results and
// the frame's object catalog; and the offscreen `covlm review sheets` run that writes them as
// PNGs. The review window fills its sheets through the same functions.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <list>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "builder/frame/frame_context.h"
#include "builder/rules.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/sheet/sheet.h"

namespace covlm::review {

// What one key frame contributes to every sheet of its items, read once: the two decoded images,
// the 2d_box of every label on each side (by label token), and the frame context (records under
// their released ids, CDQA items, plan). The 16 QA items of a frame then cost one image decode
// per side, not sixteen.
struct FrameSheetInputs {
  std::unique_ptr<FrameContext> context;
  cv::Mat ego, roadside;                       // empty when the file is missing or unreadable
  // The annotated views the model is shown in CDQA evaluation (builder/layers/annotated_views.h,
  // the release's drawing); empty when the rules draw none or an input is missing.
  cv::Mat ego_view, roadside_view;
  std::string ego_key, roadside_key;           // texture-cache keys: the image paths
  std::map<std::string, cv::Rect2f> ego_boxes, roadside_boxes;  // label token -> 2d_box
  std::vector<std::string> problems;           // files that could not be read, for the sheet
  // Why a picture is absent: "missing: PATH" or "unreadable: PATH (why)"; empty when decoded or
  // when the pair has no roadside frame at all.
  std::string ego_problem, roadside_problem;
};

// A small least-recently-used cache of FrameSheetInputs, keyed by sample id. Items arrive grouped
// by frame (item_statuses orders by sample), so two frames cover a run; the window's back key
// needs the previous frame too. Not thread-safe.
class FrameSheetCache {
 public:
  explicit FrameSheetCache(size_t capacity = 2);

  // Loads on a miss. `spd_root` is where the frame's image and label paths are relative to.
  const FrameSheetInputs& frame(db::WorkDb& db, const std::filesystem::path& spd_root,
                                const std::string& sample_id);
  // The rules (for L4's critical objects and the annotated views), loaded once per database:
  // the templates' file of the version the database was built with (its `rules_version`), else
  // the default rules file; null if it cannot be read (the sheet then lists no critical objects
  // and shows raw images rather than failing).
  const Rules* rules(db::WorkDb* db = nullptr);

  // Sheets show the annotated views (what the model saw) unless raw images are asked for; then
  // the camera images with the reviewer's boxes (released ids, colours by source).
  void show_raw_images(bool raw) { raw_images_ = raw; }
  bool raw_images() const { return raw_images_; }

  uint64_t images_decoded() const { return images_decoded_; }  // image files decoded
  uint64_t frames_loaded() const { return frames_loaded_; }    // cache misses
  // Pictures a frame should have that are missing or cannot be decoded (a truncated JPEG
  // counts: it decodes to a partly grey picture), each named once; on `log` as they are met.
  const std::vector<std::string>& bad_images() const { return bad_images_; }
  void set_log(FILE* log) { log_ = log; }
  void clear();

 private:
  size_t capacity_;
  std::list<std::pair<std::string, std::unique_ptr<FrameSheetInputs>>> entries_;  // most recent first
  std::string frames_db_;                     // the work database `frames_` was read from
  std::map<std::string, FrameRecord> frames_;  // sample id -> frame, read once per database
  std::optional<std::optional<Rules>> rules_;  // outer: tried; inner: loaded
  std::string rules_db_;                       // the database rules_ was chosen for
  uint64_t images_decoded_ = 0, frames_loaded_ = 0;
  bool raw_images_ = false;
  std::vector<std::string> bad_images_;
  std::set<std::string> bad_seen_;
  FILE* log_ = nullptr;
};

// The sheet of one item. `status` is the item's review status line as item_statuses gives it;
// without one it is looked up (a scan of the decisions, so bulk callers pass theirs). The title
// carries the item id, its layer and version; `footer` is the caller's progress line. Throws
// db::ReviewError for an unknown item.
SheetData sheet_for_item(FrameSheetCache& cache, db::WorkDb& db, const std::filesystem::path& spd_root,
                         const std::string& item_id, const std::string& footer = "");
// `version_no` 0 shows the current version; the blind audit passes 1.
SheetData sheet_for_item(FrameSheetCache& cache, db::WorkDb& db, const std::filesystem::path& spd_root,
                         const db::ItemStatus& status, const std::string& footer = "", int version_no = 0);

// All the L3 (QA) records of a frame on one sheet: each record's question, answer, reason and
// status as a text block, the rule-computed answers as fields, the failed checks, the boxes of
// every object any record refers to. `statuses` are the frame's L3 items (item_statuses with
// sample_id and layer L3); empty looks them up.
SheetData sheet_for_frame(FrameSheetCache& cache, db::WorkDb& db, const std::filesystem::path& spd_root,
                          const std::string& sample_id, std::vector<db::ItemStatus> statuses = {},
                          const std::string& footer = "");

// The database's meta spd_root (recorded by `covlm build`); throws if there is none.
std::filesystem::path recorded_spd_root(db::WorkDb& db);

struct SheetsOptions {
  std::filesystem::path work_db;
  std::filesystem::path spd_root;  // empty: the work database's meta spd_root
  std::filesystem::path out;       // created if missing
  db::StatusFilter filter;
  bool per_frame = false;  // one sheet per frame with all its QA records, named by sample id
  bool raw_images = false;  // the camera images with boxes instead of the model's annotated views
  int width = 1600, height = 900;
  // Per-frame sheets hold 16 records: drawn this tall (0: `height`) so the records fit.
  int frame_sheet_height = 2400;
  int png_threads = 2;  // PNG encoders beside the renderer (an encode costs about 2/3 of a render)
  // Below sheet_size_problem's minimum the run is refused (std::invalid_argument).
  FILE* log = nullptr;  // one line per 100 sheets and a summary; nullptr for silence
};

struct SheetsReport {
  int64_t sheets = 0;          // PNG files written
  int64_t frames = 0;          // distinct frames the sheets came from
  int64_t images_decoded = 0;  // image files decoded into a whole picture (at most two per frame)
  // Missing or undecodable pictures ("missing: PATH", "unreadable: PATH (why)"), drawn as
  // placeholders; the CLI exits non-zero for them unless --allow-missing-images.
  std::vector<std::string> bad_images;
  double seconds = 0;
};

// Renders the items the filter selects (undrafted items are skipped: they have nothing to judge)
// to out/{item_id}.png, or with per_frame to out/{sample_id}.png for every frame that has a
// selected L3 item. Each file is written under a temporary name and renamed, so a killed run
// never leaves a truncated PNG under a final name. Sets LP_NUM_THREADS=0 unless already set
// (llvmpipe then rasterises in the rendering thread and leaves the other cores to the PNG
// encoders, which matters most on a busy machine). Throws EglUnavailable when there is no
// offscreen GL, std::runtime_error for unreadable inputs or unwritable output.
SheetsReport render_review_sheets(const SheetsOptions& options);

}  // namespace covlm::review
