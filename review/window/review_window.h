// The review window (`covlm review`): a GLFW window with Dear ImGui's OpenGL3 backend drawing the
// same sheet as the offscreen renderer (draw_sheet), full window, with an overlay for the
// reviewer's progress, the key help, the mode prompts and errors. Decisions go through
// db::record_decision (as `review mark` does) and are committed before the next item is shown.
//
// Keys: P pass; O pass a version that fails its checks (a note saying why, Enter confirms); R
// reject (the category digits toggle categories, Enter confirms, then an optional note, Enter
// commits; Esc cancels); E edit the annotation JSON (Ctrl+Enter saves a corrected version and
// runs the checks on it, Esc cancels); G regenerate (a note for the drafter, Enter queues it);
// N / Right next; B / Left back; J jump or search (an item id, a part of one, or a 1-based
// index; Enter goes); U undo your last decision of this session (an appended retraction); F
// filter the queue (layer=, template=, split=, seq=, status=, check=, mine); V the annotated view
// (what the model saw) or the raw image; X boxes on or off; mouse wheel zooms the image under
// the pointer, a drag pans it, Z resets both; ? shows the keys; Q / Escape quit.
//
// The blind audit (--audit) shows each sampled item's version 1 and nothing later, has no edit,
// regenerate or override, and shows no review status, no other reviewer's name or decision.
//
// The key handling lives in ReviewController, which knows nothing of GLFW, so it can be driven
// directly; the window feeds it the keys and characters it receives, in order.
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/sheet/sheet.h"
#include "review/sheet/sheet_source.h"

namespace covlm::review {

struct ReviewWindowOptions {
  std::filesystem::path work_db;
  std::filesystem::path spd_root;  // empty: the work database's meta spd_root
  std::string reviewer;            // must be registered, unless new_reviewer
  bool new_reviewer = false;       // register the name (even one close to a registered name)
  db::StatusFilter filter;         // used when item_ids is empty
  std::vector<std::string> item_ids;  // explicit order; empty = the filter's items
  // The blind audit: decisions recorded with audit = true on version 1, the item's review
  // status hidden. Without item_ids, the items of audit_sample (0: the first sample drawn).
  bool audit = false;
  std::int64_t audit_sample = 0;
  int width = 1600, height = 900;
  // > 0: render this many frames of the first item as fast as possible, print the frame time
  // (p50, p99) and quit; no input is taken.
  int bench_frames = 0;
  // F12 writes the window as DIR/window_N.png (N = 1, 2, ...); empty: F12 does nothing.
  std::filesystem::path screenshot_dir;
  FILE* log = stderr;  // errors and a summary line at the end; nullptr for silence
};

// What the window hands the controller: a key press (by what it means here, not a key code) or
// a typed character.
struct ReviewInput {
  enum class Key {
    None, P, O, R, E, G, N, B, J, Q, U, F, V, X, Z, Left, Right, Enter, Escape, Backspace, Digit,
  };
  Key key = Key::None;
  bool ctrl = false;
  int digit = 0;           // Key::Digit: 0-9
  char32_t character = 0;  // non-zero: a typed character (key is None)

  static ReviewInput press(Key k, bool ctrl = false) { return {k, ctrl, 0, 0}; }
  static ReviewInput number(int d) { return {Key::Digit, false, d, 0}; }
  static ReviewInput typed(char32_t c) { return {Key::None, false, 0, c}; }
};

class ReviewController {
 public:
  enum class Mode { Browse, Categories, RejectNote, Edit, RegenerateNote, Jump, OverrideNote, Filter };

  // How one picture is shown: zoom >= 1 around the point (cx, cy) of the image (0-1 each).
  struct ImageView {
    float zoom = 1, cx = 0.5f, cy = 0.5f;
  };

  // One field of the annotation in the editor: strings as text (wrapped on screen: soft line
  // breaks are spaces turned into newlines, and back on save), anything else as JSON.
  struct EditField {
    std::string key, text;
    bool is_string = true;
    bool had_newline = false;  // the stored string has real line breaks: not re-wrapped
  };

  // Reads the queue (explicit ids, the audit sample's items, or the filter's drafted items) and
  // the reviewer's earlier decisions on it. Throws db::ReviewError for an unknown item id, an
  // audit item outside the sample, or an unregistered reviewer name.
  ReviewController(db::WorkDb& db, std::filesystem::path spd_root, const ReviewWindowOptions& options);

  // Applies one input. Returns true when the item on screen changes: the caller draws it before
  // handing over further input, so no key acts on an item the reviewer has not seen.
  bool handle(const ReviewInput& in);

  // The sheet of the current item with the progress footer (built on first use per item).
  const SheetData& sheet();
  size_t size() const { return queue_.size(); }
  size_t index() const { return index_; }
  const std::string& item_id() const;  // "" when the queue is empty
  Mode mode() const { return mode_; }
  bool quit() const { return quit_; }

  // Mode state, for the overlay.
  const std::set<int>& categories() const { return categories_; }
  const std::vector<db::IssueCategory>& category_list() const { return category_list_; }
  const std::string& text() const { return text_; }  // the note or the jump target being typed
  // The whole annotation as JSON: saved instead of the fields when it was changed (scripts and
  // tests edit it; the window edits edit_fields()).
  std::string& edit_buffer() { return edit_; }
  const std::string& edit_error() const { return edit_error_; }
  const std::string& message() const { return message_; }
  bool message_is_error() const { return message_error_; }
  bool audit() const { return audit_; }

  // Display state.
  ImageView& image_view(int side) { return views_[side ? 1 : 0]; }  // 0 ego, 1 roadside
  bool boxes_shown() const { return boxes_; }
  bool raw_images() const { return raw_; }
  bool help_shown() const { return help_; }
  const std::string& filter_text() const { return filter_text_; }

  // The editor's fields (ImGui writes their text) and the checks run on them as they are.
  std::vector<EditField>& edit_fields() { return fields_; }
  // Runs every check on the fields as they stand now (the window calls it shortly after the
  // reviewer stops typing); results in live_checks(), or why they could not run.
  void run_live_checks();
  const std::vector<db::CheckRecord>& live_checks() const { return live_checks_; }
  const std::string& live_error() const { return live_error_; }
  bool live_checked() const { return live_checked_; }

  // "item 3 / 40 | reviewer ana | done 2 / 40, left for me 38 | session 1 pass, 1 reject"
  std::string progress_text() const;
  size_t done() const;
  size_t left_for_me() const { return queue_.size() - done(); }
  int session_passes() const { return passes_; }
  int session_rejects() const { return rejects_; }

 private:
  struct Entry {
    db::ItemStatus status;
    bool loaded = false;  // status refreshed and sheet built since the last change
    SheetData sheet;
  };
  Entry& current();
  void load_current();
  void invalidate_current();
  bool go_to(size_t i);
  bool advance();
  void set_message(std::string m, bool error);
  bool record(const Entry& e, int version, db::Verdict verdict, const std::string& override_note = "");
  bool commit_pass();
  bool commit_override();
  bool commit_reject();
  bool commit_edit();
  bool commit_regeneration();
  bool commit_jump();
  std::optional<int> decision_version(const Entry& e);
  void begin_edit();
  bool undo();
  bool commit_filter();
  std::string edit_json(std::string& error) const;  // the fields as the annotation JSON
  void set_display(bool raw, bool boxes);

  db::WorkDb& db_;
  std::filesystem::path spd_root_;
  std::string reviewer_;
  bool audit_ = false;
  FrameSheetCache cache_;
  std::vector<Entry> queue_;
  size_t index_ = 0;
  Mode mode_ = Mode::Browse;
  bool quit_ = false;
  // The character the key that opened a text field is about to type ('g', 'j'): dropped if it
  // is the next input, so the field starts empty.
  char32_t swallow_char_ = 0;
  std::set<int> categories_;
  std::vector<db::IssueCategory> category_list_;
  std::string text_, edit_, edit_base_, edit_error_;
  std::string message_;
  bool message_error_ = false;
  std::map<std::string, std::set<int>> decided_;  // item -> versions this reviewer judged
  int passes_ = 0, rejects_ = 0;
  // This session's decisions, newest last: what U takes back.
  struct Made {
    std::string uid, item_id, verdict;
    int version = 0;
  };
  std::vector<Made> made_;
  std::vector<db::ItemStatus> all_items_;  // the queue before any F filter
  std::string filter_text_;
  ImageView views_[2];
  bool boxes_ = true, raw_ = false, help_ = false;
  std::vector<EditField> fields_;
  std::vector<db::CheckRecord> live_checks_;
  std::string live_error_;
  bool live_checked_ = false;
};

// Opens the window on $DISPLAY and runs until Q, Escape or the window is closed. Returns 0 after
// a normal quit (also when the queue is empty: nothing to show), 1 when no window or GL 3.3
// context can be made, 2 for bad input (unknown item, bad reviewer name, no work database).
int run_review_window(const ReviewWindowOptions& options);

}  // namespace covlm::review
