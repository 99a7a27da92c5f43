// The review window (`covlm review`): a GLFW window with Dear ImGui's OpenGL3 backend drawing the
// same sheet as the offscreen renderer (draw_sheet), full window, with an overlay for the
// reviewer's progress, the key help, the mode prompts and errors. Decisions go through
// db::record_decision (as `review mark` does) and are committed before the next item is shown.
//
// Keys: P pass; O pass a version that fails its checks (a note saying why, Enter confirms); R
// reject (the category digits toggle categories, Enter confirms, then an optional note, Enter
// commits; Esc cancels); E edit the annotation JSON (Ctrl+Enter saves a corrected version and
// runs the checks on it, Esc cancels); G regenerate (a note for the drafter, Enter queues it);
// N / Right next; B / Left back; J jump (an item id or a 1-based index, Enter goes); Q / Escape
// quit.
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
  FILE* log = stderr;  // errors and a summary line at the end; nullptr for silence
};

// What the window hands the controller: a key press (by what it means here, not a key code) or
// a typed character.
struct ReviewInput {
  enum class Key {
    None, P, O, R, E, G, N, B, J, Q, Left, Right, Enter, Escape, Backspace, Digit,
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
  enum class Mode { Browse, Categories, RejectNote, Edit, RegenerateNote, Jump, OverrideNote };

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
  std::string& edit_buffer() { return edit_; }       // the JSON being edited (ImGui writes it)
  const std::string& edit_error() const { return edit_error_; }
  const std::string& message() const { return message_; }
  bool message_is_error() const { return message_error_; }
  bool audit() const { return audit_; }

  // "item 3 / 40 | reviewer ana | done 2 / 40 | session 1 pass, 1 reject"
  std::string progress_text() const;
  size_t done() const;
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
  std::string text_, edit_, edit_error_;
  std::string message_;
  bool message_error_ = false;
  std::map<std::string, std::set<int>> decided_;  // item -> versions this reviewer judged
  int passes_ = 0, rejects_ = 0;
};

// Opens the window on $DISPLAY and runs until Q, Escape or the window is closed. Returns 0 after
// a normal quit (also when the queue is empty: nothing to show), 1 when no window or GL 3.3
// context can be made, 2 for bad input (unknown item, bad reviewer name, no work database).
int run_review_window(const ReviewWindowOptions& options);

}  // namespace covlm::review
