#include "review/window/review_window.h"

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
// Our own GL calls go through libOpenGL (glvnd), which dispatches to the GLX context GLFW made
// current; the ImGui backend loads its own pointers.
#define GL_GLEXT_PROTOTYPES
#include <GL/glcorearb.h>

#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_opengl3.h>
#include <imgui.h>
#include <imgui_stdlib.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <utility>

#include <nlohmann/json.hpp>

#include "builder/drafts/evaluate.h"
#include "builder/drafts/prompts.h"
#include "builder/layers/layer.h"
#include "builder/layers/templates.h"
#include "builder/paths.h"
#include "db/audit_db.h"
#include "db/drafts_db.h"
#include "review/sheet/gl_texture.h"
#include "db/review_retractions.h"
#include "review/window/correction.h"

namespace covlm::review {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kKeyHelp = "P pass  R reject  E edit  U undo  N/B next/back  ? all keys";
constexpr const char* kAuditKeyHelp = "P pass  R reject  N/B next/back  ? all keys";

void append_utf8(std::string& s, char32_t c) {
  if (c < 0x80) {
    s += static_cast<char>(c);
  } else if (c < 0x800) {
    s += static_cast<char>(0xC0 | (c >> 6));
    s += static_cast<char>(0x80 | (c & 0x3F));
  } else if (c < 0x10000) {
    s += static_cast<char>(0xE0 | (c >> 12));
    s += static_cast<char>(0x80 | ((c >> 6) & 0x3F));
    s += static_cast<char>(0x80 | (c & 0x3F));
  } else {
    s += static_cast<char>(0xF0 | (c >> 18));
    s += static_cast<char>(0x80 | ((c >> 12) & 0x3F));
    s += static_cast<char>(0x80 | ((c >> 6) & 0x3F));
    s += static_cast<char>(0x80 | (c & 0x3F));
  }
}

void pop_utf8(std::string& s) {
  while (!s.empty()) {
    const unsigned char last = static_cast<unsigned char>(s.back());
    s.pop_back();
    if ((last & 0xC0) != 0x80) return;  // a lead byte or ASCII: the character is gone
  }
}

std::string trimmed(const std::string& s) {
  size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// ReviewController

ReviewController::ReviewController(db::WorkDb& db, fs::path spd_root, const ReviewWindowOptions& o)
    : db_(db), spd_root_(std::move(spd_root)), reviewer_(o.reviewer), audit_(o.audit), cache_(3) {
  db::Connection& c = db_.conn();
  if (o.new_reviewer) db::register_reviewer(c, reviewer_, /*allow_similar=*/true);
  else db::require_reviewer(c, reviewer_);
  category_list_ = db::issue_categories(c);
  std::vector<std::string> ids = o.item_ids;
  if (audit_ && ids.empty())
    for (const auto& it : db::require_audit_sample(c, o.audit_sample).items) ids.push_back(it.item_id);
  if (audit_)
    for (const auto& id : ids)
      if (!db::is_in_audit_sample(c, id)) throw db::ReviewError("item '" + id + "' is in no audit sample");
  if (ids.empty()) {
    for (auto& st : db::item_statuses(c, o.filter))
      if (st.version_no > 0) queue_.push_back({std::move(st), false, {}});
  } else {
    std::map<std::string, db::ItemStatus> all;
    for (auto& st : db::item_statuses(c)) all.emplace(st.item_id, std::move(st));
    for (const auto& id : ids) {
      auto it = all.find(id);
      std::string why;
      if (!parse_item_id(id, &why)) throw db::ReviewError(why);
      if (it == all.end()) throw db::ReviewError("unknown item '" + id + "'");
      queue_.push_back({it->second, false, {}});
    }
  }
  for (const auto& d : db::decisions(c, "", audit_))
    if (d.reviewer == reviewer_ && d.retracted_at.empty()) decided_[d.item_id].insert(d.version_no);
  for (const auto& e : queue_) all_items_.push_back(e.status);
  if (queue_.empty()) set_message("no items to review with this filter", false);
}

const std::string& ReviewController::item_id() const {
  static const std::string none;
  return queue_.empty() ? none : queue_[index_].status.item_id;
}

ReviewController::Entry& ReviewController::current() { return queue_.at(index_); }

size_t ReviewController::done() const {
  size_t n = 0;
  for (const auto& e : queue_) {
    auto it = decided_.find(e.status.item_id);
    if (it != decided_.end() && it->second.count(audit_ ? 1 : e.status.version_no)) ++n;
  }
  return n;
}

std::string ReviewController::progress_text() const {
  std::string s = queue_.empty() ? "no items" : "item " + std::to_string(index_ + 1) + " / " + std::to_string(queue_.size());
  s += " | reviewer " + reviewer_;
  if (audit_) s += " (audit)";
  s += " | done " + std::to_string(done()) + " / " + std::to_string(queue_.size()) + ", left for me " +
       std::to_string(left_for_me());
  if (!filter_text_.empty()) s += " | filter " + filter_text_;
  s += " | session " + std::to_string(passes_) + " pass, " + std::to_string(rejects_) + " reject";
  return s;
}

void ReviewController::set_message(std::string m, bool error) {
  message_ = std::move(m);
  message_error_ = error;
}

void ReviewController::invalidate_current() {
  if (!queue_.empty()) current().loaded = false;
}

// The status is read again whenever an item comes on screen, so a decision another reviewer
// (or this one, a moment ago) recorded shows in the title.
void ReviewController::load_current() {
  if (queue_.empty()) return;
  Entry& e = current();
  if (e.loaded) return;
  e.loaded = true;
  try {
    if (auto st = db::item_status(db_.conn(), e.status.item_id)) e.status = *st;
    // Blind: the audit sees the first draft only, never a correction made since.
    e.sheet = sheet_for_item(cache_, db_, spd_root_, e.status, "", audit_ ? 1 : 0);
  } catch (const std::exception& ex) {
    e.sheet = SheetData{};
    e.sheet.item_id = e.status.item_id;
    e.sheet.layer = e.status.layer;
    e.sheet.text = {{"This item cannot be shown", ex.what()}};
    set_message(std::string("cannot show ") + e.status.item_id + ": " + ex.what(), true);
  }
  // Blind: the audit reviewer must not see how the main review judged the item.
  if (audit_) e.sheet.status = "audit";
}

const SheetData& ReviewController::sheet() {
  static SheetData empty;
  if (queue_.empty()) {
    empty.item_id = "(no items to review)";
    empty.footer = progress_text() + "   |   Q quit";
    return empty;
  }
  load_current();
  SheetData& s = current().sheet;
  s.footer = progress_text() + "   |   " + (audit_ ? kAuditKeyHelp : kKeyHelp);
  if (!boxes_) {
    s.ego.boxes.clear();
    s.roadside.boxes.clear();
  }
  return s;
}

bool ReviewController::go_to(size_t i) {
  if (queue_.empty()) return false;
  if (i >= queue_.size()) {
    set_message(i == queue_.size() ? "this is the last item" : "no such item", false);
    return false;
  }
  mode_ = Mode::Browse;
  index_ = i;
  invalidate_current();
  return true;
}

bool ReviewController::advance() {
  if (index_ + 1 < queue_.size()) return go_to(index_ + 1);
  invalidate_current();  // stays on screen with its new status
  set_message(message_ + " | end of the queue (" + std::to_string(done()) + " / " + std::to_string(queue_.size()) +
                  " done); Q quits",
              message_error_);
  return true;
}

// The version on screen: the audit's sheet shows version 1, the review's the current one.
std::optional<int> ReviewController::decision_version(const Entry& e) {
  if (audit_) return 1;
  if (e.status.version_no < 1) {
    set_message(e.status.item_id + " has no version to judge", true);
    return std::nullopt;
  }
  return e.status.version_no;
}

// Pass and reject alike: the decision on the version shown, committed before anything moves on.
bool ReviewController::record(const Entry& e, int version, db::Verdict verdict, const std::string& override_note) {
  db::DecisionInput d;
  d.item_id = e.status.item_id;
  d.reviewer = reviewer_;
  d.verdict = verdict;
  if (verdict == db::Verdict::Reject) {
    for (int n : categories_) d.categories.push_back(std::to_string(n));
    d.note = trimmed(text_);
  }
  d.source = "window";
  d.version_no = version;
  d.audit = audit_;
  d.override_checks = override_note;
  // The hash of the text on screen: if another process added a version meanwhile, the
  // decision still names the text this reviewer saw.
  if (const auto v = db::item_version(db_.conn(), d.item_id, version)) d.content_sha256 = db::content_sha256(v->content_json);
  try {
    const db::Decision made = db::record_decision(db_.conn(), d);
    made_.push_back({made.uid, made.item_id, made.verdict, made.version_no});
  } catch (const std::exception& ex) {
    set_message(std::string("not recorded: ") + ex.what(), true);
    return false;
  }
  decided_[d.item_id].insert(version);
  return true;
}

bool ReviewController::commit_pass() {
  load_current();
  Entry& e = current();
  const auto v = decision_version(e);
  if (!v) return false;
  if (!audit_ && e.status.draft_status != "passed") {
    set_message(e.status.item_id + " version " + std::to_string(*v) +
                    (e.status.draft_status == "unchecked" ? std::string(" has not been checked")
                                                          : std::string(" fails its checks")) +
                    ": not passed; O passes it with an override note",
                true);
    return false;
  }
  if (!record(e, *v, db::Verdict::Pass)) return false;
  ++passes_;
  set_message("pass recorded for " + e.status.item_id + " (version " + std::to_string(*v) + ")", false);
  return advance();
}

bool ReviewController::commit_override() {
  load_current();
  Entry& e = current();
  const std::string why = trimmed(text_);
  if (why.empty()) {
    set_message("an override needs a note saying why the failing checks do not matter", true);
    return false;
  }
  const auto v = decision_version(e);
  if (!v || !record(e, *v, db::Verdict::Pass, why)) return false;
  ++passes_;
  mode_ = Mode::Browse;
  set_message("pass with override recorded for " + e.status.item_id + " (version " + std::to_string(*v) + ")", false);
  return advance();
}

bool ReviewController::commit_reject() {
  load_current();
  Entry& e = current();
  const auto v = decision_version(e);
  if (!v) {
    mode_ = Mode::Browse;
    return false;
  }
  // On failure it stays in the note field: Enter tries again, Esc gives up.
  if (!record(e, *v, db::Verdict::Reject)) return false;
  ++rejects_;
  mode_ = Mode::Browse;
  std::string cats;
  for (int n : categories_) cats += (cats.empty() ? "" : ", ") + std::to_string(n);
  set_message("reject recorded for " + e.status.item_id + " (categories " + cats + ")", false);
  return advance();
}

void ReviewController::begin_edit() {
  load_current();
  const auto v = db::current_version(db_.conn(), item_id());
  if (!v) {
    set_message(item_id() + " has no version to edit", true);
    return;
  }
  fields_.clear();
  try {
    const json content = json::parse(v->content_json);
    edit_ = content.dump(2);
    if (content.is_object())
      for (auto it = content.begin(); it != content.end(); ++it) {
        EditField f;
        f.key = it.key();
        f.is_string = it->is_string();
        f.text = f.is_string ? it->get<std::string>() : it->dump();
        f.had_newline = f.text.find('\n') != std::string::npos;
        fields_.push_back(std::move(f));
      }
  } catch (const json::exception&) {
    edit_ = v->content_json;
  }
  edit_base_ = edit_;
  edit_error_.clear();
  live_checks_.clear();
  live_error_.clear();
  live_checked_ = false;
  mode_ = Mode::Edit;
  set_message("editing " + item_id() + " version " + std::to_string(v->version_no) +
                  ": Ctrl+Enter saves a corrected version, Esc cancels",
              false);
}

// The fields as one JSON object; `error` names a field whose JSON does not parse.
std::string ReviewController::edit_json(std::string& error) const {
  if (edit_ != edit_base_ || fields_.empty()) return edit_;
  json out = json::object();
  for (const EditField& f : fields_) {
    if (f.is_string) {
      std::string text = f.text;
      // Line breaks the editor added to wrap are spaces in the stored text.
      if (!f.had_newline) std::replace(text.begin(), text.end(), '\n', ' ');
      out[f.key] = text;
      continue;
    }
    try {
      out[f.key] = json::parse(f.text);
    } catch (const json::exception& ex) {
      error = "field '" + f.key + "' is not valid JSON: " + ex.what();
      return "";
    }
  }
  return out.dump();
}

void ReviewController::run_live_checks() {
  live_checks_.clear();
  live_error_.clear();
  live_checked_ = false;
  if (queue_.empty()) return;
  std::string error;
  const std::string text = edit_json(error);
  if (!error.empty()) {
    live_error_ = error;
    return;
  }
  const FrameContext* ctx = nullptr;
  try {
    ctx = cache_.frame(db_, spd_root_, current().status.sample_id).context.get();
  } catch (const std::exception&) {
    // run_checks loads the frame itself.
  }
  const CorrectionResult r = run_checks(db_, current().status.item_id, text, ctx);
  live_checked_ = r.checked;
  live_checks_ = r.checks;
  live_error_ = r.error;
}

bool ReviewController::commit_edit() {
  json content;
  std::string field_error;
  const std::string text = edit_json(field_error);
  if (!field_error.empty()) {
    edit_error_ = field_error;
    set_message("not saved: " + field_error, true);
    return false;
  }
  try {
    content = json::parse(text);
  } catch (const json::exception& ex) {
    edit_error_ = ex.what();
    set_message("not saved: the annotation is not valid JSON", true);
    return false;
  }
  if (!content.is_object()) {
    edit_error_ = "the annotation must be a JSON object";
    set_message("not saved: " + edit_error_, true);
    return false;
  }
  const Entry& e = current();
  CorrectionResult r;
  try {
    const FrameContext* ctx = nullptr;
    try {
      ctx = cache_.frame(db_, spd_root_, e.status.sample_id).context.get();
    } catch (const std::exception&) {
      // save_correction loads the frame itself.
    }
    r = save_correction(db_, e.status.item_id, reviewer_, content.dump(), "edited in the review window", ctx);
  } catch (const std::exception& ex) {
    set_message(std::string("not saved: ") + ex.what(), true);
    return false;
  }
  const int version = r.version_no;
  mode_ = Mode::Browse;
  edit_error_.clear();
  std::size_t failed = 0;
  for (const auto& c : r.checks) failed += c.passed ? 0 : 1;
  const std::string checked = !r.checked ? "checks not run: " + r.error
                              : r.passed ? std::string("checks pass")
                                         : std::to_string(failed) + " check(s) fail: it needs an override to pass";
  invalidate_current();
  set_message("saved " + e.status.item_id + " as version " + std::to_string(version) + " (" + checked +
                  "); judge it again",
              false);
  return true;
}

bool ReviewController::commit_regeneration() {
  const std::string id = item_id();
  try {
    db::request_regeneration(db_.conn(), id, reviewer_, trimmed(text_));
  } catch (const std::exception& ex) {
    set_message(std::string("not queued: ") + ex.what(), true);
    return false;
  }
  mode_ = Mode::Browse;
  set_message("regeneration requested for " + id, false);
  return advance();
}

bool ReviewController::commit_jump() {
  const std::string t = trimmed(text_);
  mode_ = Mode::Browse;
  if (t.empty()) return false;
  if (std::all_of(t.begin(), t.end(), [](char ch) { return ch >= '0' && ch <= '9'; })) {
    const size_t n = t.size() > 9 ? 0 : std::stoul(t);
    if (n < 1 || n > queue_.size()) {
      set_message("no item " + t + " (1-" + std::to_string(queue_.size()) + ")", true);
      return false;
    }
    set_message("", false);
    return go_to(n - 1);
  }
  for (size_t i = 0; i < queue_.size(); ++i)
    if (queue_[i].status.item_id == t) {
      set_message("", false);
      return go_to(i);
    }
  // Outside the queue: shown next, so back returns to where the reviewer was.
  const auto st = db::item_status(db_.conn(), t);
  if (!st) {
    // A search: the next item of the queue (after this one, wrapping) whose id contains it.
    for (size_t k = 1; k <= queue_.size(); ++k) {
      const size_t i = (index_ + k) % queue_.size();
      if (queue_[i].status.item_id.find(t) != std::string::npos) {
        set_message("found '" + t + "': " + queue_[i].status.item_id, false);
        return go_to(i);
      }
    }
    set_message("no item '" + t + "', and no item of this queue contains it", true);
    return false;
  }
  if (audit_ && !db::is_in_audit_sample(db_.conn(), t)) {
    set_message(t + " is in no audit sample", true);
    return false;
  }
  const size_t at = queue_.empty() ? 0 : index_ + 1;
  queue_.insert(queue_.begin() + static_cast<std::ptrdiff_t>(at), Entry{*st, false, {}});
  set_message(t + " added to this queue", false);
  if (queue_.size() == 1) {
    index_ = 0;
    return true;
  }
  return go_to(at);
}

// Takes back this session's newest decision not yet taken back: a retraction row is appended
// (the decision stays on record and in the history), and the item comes on screen.
bool ReviewController::undo() {
  if (audit_) {
    set_message("audit decisions are not undone: the agreement figures count every blind verdict", true);
    return false;
  }
  if (made_.empty()) {
    set_message("nothing to undo: no decision of yours in this session", false);
    return false;
  }
  const Made m = made_.back();
  try {
    db::retract_decision(db_.conn(), m.uid, reviewer_, "window");
  } catch (const std::exception& ex) {
    set_message(std::string("not undone: ") + ex.what(), true);
    return false;
  }
  made_.pop_back();
  (m.verdict == "pass" ? passes_ : rejects_) -= 1;
  // Still judged if an earlier decision of this reviewer on that version stands.
  std::set<int> versions;
  for (const auto& d : db::decisions(db_.conn(), m.item_id, false))
    if (d.reviewer == reviewer_ && d.retracted_at.empty()) versions.insert(d.version_no);
  decided_[m.item_id] = versions;
  set_message("undid your " + m.verdict + " of " + m.item_id + " (version " + std::to_string(m.version) +
                  "): a retraction is recorded, the history shows both",
              false);
  for (size_t i = 0; i < queue_.size(); ++i)
    if (queue_[i].status.item_id == m.item_id) {
      if (i == index_) {
        invalidate_current();
        return true;
      }
      return go_to(i);
    }
  invalidate_current();
  return true;
}

void ReviewController::set_display(bool raw, bool boxes) {
  raw_ = raw;
  boxes_ = boxes;
  // Boxes off shows the camera image: the annotated view has its boxes drawn in.
  cache_.show_raw_images(raw_ || !boxes_);
  for (auto& e : queue_) e.loaded = false;
}

namespace {

std::string lowered(std::string s) {
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return s;
}

}  // namespace

// "layer=L3 template=maneuver_choice split=val seq=0003 status=pending check=direction mine":
// the queue becomes the items of the window's own queue that match every term; empty clears.
bool ReviewController::commit_filter() {
  const std::string expr = trimmed(text_);
  mode_ = Mode::Browse;
  db::StatusFilter f;
  std::string sequence, check;
  bool mine = false;
  std::stringstream terms(expr);
  for (std::string term; terms >> term;) {
    if (term == "mine") {
      mine = true;
      continue;
    }
    const size_t eq = term.find('=');
    const std::string key = eq == std::string::npos ? term : term.substr(0, eq);
    const std::string value = eq == std::string::npos ? "" : term.substr(eq + 1);
    if (value.empty() && key != "mine") {
      set_message("filter term '" + term + "': expected key=value (layer, template, split, seq, status, check) or mine",
                  true);
      return false;
    }
    if (key == "layer") f.layer = value;
    else if (key == "template") f.template_id = value;
    else if (key == "split") f.split = value;
    else if (key == "seq" || key == "sequence") sequence = value;
    else if (key == "status") f.status = value;
    else if (key == "check") check = value;
    else {
      set_message("unknown filter key '" + key + "' (layer, template, split, seq, status, check, mine)", true);
      return false;
    }
  }
  if (!f.layer.empty() && !is_drafted_layer(f.layer)) {
    set_message("filter layer=" + f.layer + ": expected L2, L3 or L4", true);
    return false;
  }
  if (!f.status.empty() && !db::parse_review_status(f.status)) {
    set_message("filter status=" + f.status + ": expected one of " + db::review_status_names(), true);
    return false;
  }
  std::map<std::string, std::string> sequence_of;
  if (!sequence.empty())
    for (const auto& fr : db_.frames()) sequence_of[fr.sample_id] = fr.sequence_id;
  // Current statuses (another reviewer may have judged meanwhile), only of this window's items.
  std::map<std::string, db::ItemStatus> now;
  for (auto& st : db::item_statuses(db_.conn(), f)) now.emplace(st.item_id, std::move(st));
  std::vector<Entry> kept;
  for (const auto& base : all_items_) {
    auto it = now.find(base.item_id);
    if (it == now.end()) continue;
    const db::ItemStatus& st = it->second;
    if (!sequence.empty() && sequence_of[st.sample_id] != sequence) continue;
    if (mine) {
      auto d = decided_.find(st.item_id);
      if (d != decided_.end() && d->second.count(audit_ ? 1 : st.version_no)) continue;
    }
    if (!check.empty()) {
      const auto v = db::current_version(db_.conn(), st.item_id);
      const bool fails = v && std::any_of(v->checks.begin(), v->checks.end(), [&](const db::CheckRecord& c) {
                           return !c.passed && lowered(c.check) == lowered(check);
                         });
      if (!fails) continue;
    }
    kept.push_back({st, false, {}});
  }
  if (kept.empty()) {
    set_message("no item of this queue matches '" + expr + "'; the queue is unchanged", true);
    return false;
  }
  const std::string was = item_id();
  queue_ = std::move(kept);
  filter_text_ = expr;
  index_ = 0;
  for (size_t i = 0; i < queue_.size(); ++i)
    if (queue_[i].status.item_id == was) index_ = i;
  set_message(expr.empty() ? "filter cleared: " + std::to_string(queue_.size()) + " items"
                           : "filter '" + expr + "': " + std::to_string(queue_.size()) + " of " +
                                 std::to_string(all_items_.size()) + " items",
              false);
  invalidate_current();
  return true;
}

bool ReviewController::handle(const ReviewInput& in) {
  using K = ReviewInput::Key;
  if (in.character != 0) {
    const char32_t swallow = std::exchange(swallow_char_, 0);
    if (swallow != 0 && (in.character == swallow || in.character == swallow - 32)) return false;
    if (mode_ == Mode::RejectNote || mode_ == Mode::RegenerateNote || mode_ == Mode::Jump ||
        mode_ == Mode::OverrideNote || mode_ == Mode::Filter)
      append_utf8(text_, in.character);
    else if (mode_ == Mode::Browse && in.character == U'?')
      help_ = !help_;
    return false;
  }
  swallow_char_ = 0;
  const bool empty = queue_.empty();
  switch (mode_) {
    case Mode::Browse:
      if (audit_ && (in.key == K::E || in.key == K::G || in.key == K::O)) {
        set_message("the audit judges the first draft as it is: no edit, regenerate or override here", true);
        return false;
      }
      switch (in.key) {
        case K::P: return empty ? false : commit_pass();
        case K::O:
          if (empty) return false;
          load_current();
          mode_ = Mode::OverrideNote;
          text_.clear();
          swallow_char_ = U'o';
          set_message("pass " + item_id() + " over its failing checks: say why, Enter confirms, Esc cancels", false);
          return false;
        case K::R:
          if (empty) return false;
          load_current();
          mode_ = Mode::Categories;
          categories_.clear();
          set_message("reject " + item_id() + ": " + db::issue_category_numbers() +
                          " toggle categories, Enter confirms, Esc cancels",
                      false);
          return false;
        case K::E:
          if (!empty) begin_edit();
          return false;
        case K::G:
          if (empty) return false;
          mode_ = Mode::RegenerateNote;
          text_.clear();
          swallow_char_ = U'g';
          set_message("regenerate " + item_id() + ": a note for the drafter, Enter queues, Esc cancels", false);
          return false;
        case K::N:
        case K::Right: return go_to(index_ + 1);
        case K::B:
        case K::Left:
          if (index_ == 0) {
            set_message("this is the first item", false);
            return false;
          }
          return go_to(index_ - 1);
        case K::J:
          mode_ = Mode::Jump;
          text_.clear();
          swallow_char_ = U'j';
          set_message("jump: an item id or 1-" + std::to_string(queue_.size()) + ", Enter goes, Esc cancels", false);
          return false;
        case K::U: return undo();
        case K::F:
          mode_ = Mode::Filter;
          text_ = filter_text_;
          swallow_char_ = U'f';
          set_message("filter: layer= template= split= seq= status= check= mine; Enter applies, empty clears, Esc cancels",
                      false);
          return false;
        case K::V:
          set_display(!raw_, boxes_);
          set_message(raw_ ? "raw camera images with the reviewer's boxes (V: the annotated views the model saw)"
                           : "annotated views: what the model saw (V: raw images)",
                      false);
          return true;
        case K::X:
          set_display(raw_, !boxes_);
          set_message(boxes_ ? "boxes on (X hides them)" : "boxes off: the camera images as taken (X shows them)", false);
          return true;
        case K::Z:
          views_[0] = views_[1] = ImageView{};
          return false;
        case K::Q:
        case K::Escape:
          if (help_) {
            help_ = false;
            return false;
          }
          quit_ = true;
          return false;
        default: return false;
      }
    case Mode::Categories:
      if (in.key == K::Digit) {
        const bool known = std::any_of(category_list_.begin(), category_list_.end(),
                                       [&](const db::IssueCategory& c) { return c.number == in.digit; });
        if (!known) return false;
        if (!categories_.erase(in.digit)) categories_.insert(in.digit);
      } else if (in.key == K::Enter) {
        if (categories_.empty()) {
          set_message("a reject needs at least one category: press " + db::issue_category_numbers(), true);
          return false;
        }
        mode_ = Mode::RejectNote;
        text_.clear();
        set_message("reject " + item_id() + ": optional note, Enter commits, Esc cancels", false);
      } else if (in.key == K::Escape) {
        mode_ = Mode::Browse;
        set_message("reject cancelled", false);
      }
      return false;
    case Mode::RejectNote:
    case Mode::RegenerateNote:
    case Mode::Jump:
    case Mode::OverrideNote:
    case Mode::Filter:
      if (in.key == K::Enter) {
        return mode_ == Mode::RejectNote       ? commit_reject()
               : mode_ == Mode::RegenerateNote ? commit_regeneration()
               : mode_ == Mode::OverrideNote   ? commit_override()
               : mode_ == Mode::Filter         ? commit_filter()
                                               : commit_jump();
      }
      if (in.key == K::Escape) {
        set_message(mode_ == Mode::RejectNote     ? "reject cancelled"
                    : mode_ == Mode::Jump         ? ""
                    : mode_ == Mode::OverrideNote ? "override cancelled"
                    : mode_ == Mode::Filter       ? "filter unchanged"
                                                  : "regeneration cancelled",
                    false);
        mode_ = Mode::Browse;
      } else if (in.key == K::Backspace) {
        pop_utf8(text_);
      }
      return false;
    case Mode::Edit:
      if (in.key == K::Enter && in.ctrl) return commit_edit();
      if (in.key == K::Escape) {
        mode_ = Mode::Browse;
        set_message("edit cancelled", false);
      }
      return false;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// The window

namespace {

std::string g_glfw_error;  // the last GLFW error, for the message when the window cannot open

void on_glfw_error(int code, const char* description) {
  g_glfw_error = std::string(description ? description : "?") + " (" + std::to_string(code) + ")";
}

// Keys and characters in arrival order; handled after the frame that shows the current item.
struct WindowInput {
  std::deque<ReviewInput> pending;
  bool editing = false;  // the JSON editor is open
  int screenshots_asked = 0;  // F12 presses not yet written
  // ImGui 1.86 samples key state once per frame, so a key pressed and released between two
  // frames (a quick tap on a slow software-rendered frame) would never reach the editor. Each
  // key changes state for ImGui at most once per frame; later changes wait, in order.
  uint64_t frame = 0;
  std::map<int, uint64_t> changed_in_frame;
  struct KeyEvent {
    int key, scancode, action, mods;
  };
  std::deque<KeyEvent> held;

  bool may_change(int key) const {
    auto c = changed_in_frame.find(key);
    return c == changed_in_frame.end() || c->second != frame;
  }
  void forward(GLFWwindow* w, const KeyEvent& e) {
    if (e.action != GLFW_REPEAT) changed_in_frame[e.key] = frame;
    ImGui_ImplGlfw_KeyCallback(w, e.key, e.scancode, e.action, e.mods);
  }
  // From GLFW's key callback.
  void key_to_imgui(GLFWwindow* w, const KeyEvent& e) {
    const bool queued = std::any_of(held.begin(), held.end(), [&](const KeyEvent& h) { return h.key == e.key; });
    if (queued || (e.action != GLFW_REPEAT && !may_change(e.key)))
      held.push_back(e);
    else
      forward(w, e);
  }
  // Before ImGui::NewFrame (the backend's key callback sets io.KeyCtrl and friends, which must
  // not change within a frame).
  void before_frame(GLFWwindow* w) {
    std::deque<KeyEvent> keep;
    std::set<int> waiting;
    for (const KeyEvent& e : held) {
      if (waiting.count(e.key) || (e.action != GLFW_REPEAT && !may_change(e.key))) {
        waiting.insert(e.key);
        keep.push_back(e);
      } else {
        forward(w, e);
      }
    }
    held.swap(keep);
  }
  void after_frame() { ++frame; }
  bool busy() const { return !pending.empty() || !held.empty(); }
};

std::optional<ReviewInput> translate_key(int key, int action, int mods) {
  using K = ReviewInput::Key;
  const bool ctrl = (mods & GLFW_MOD_CONTROL) != 0;
  if (action == GLFW_REPEAT) {
    // Held keys repeat only where repeating is harmless.
    if (key == GLFW_KEY_BACKSPACE) return ReviewInput::press(K::Backspace);
    return std::nullopt;
  }
  if (action != GLFW_PRESS) return std::nullopt;
  if (key >= GLFW_KEY_0 && key <= GLFW_KEY_9) return ReviewInput::number(key - GLFW_KEY_0);
  if (key >= GLFW_KEY_KP_0 && key <= GLFW_KEY_KP_9) return ReviewInput::number(key - GLFW_KEY_KP_0);
  switch (key) {
    case GLFW_KEY_P: return ReviewInput::press(K::P, ctrl);
    case GLFW_KEY_O: return ReviewInput::press(K::O, ctrl);
    case GLFW_KEY_R: return ReviewInput::press(K::R, ctrl);
    case GLFW_KEY_E: return ReviewInput::press(K::E, ctrl);
    case GLFW_KEY_G: return ReviewInput::press(K::G, ctrl);
    case GLFW_KEY_N: return ReviewInput::press(K::N, ctrl);
    case GLFW_KEY_B: return ReviewInput::press(K::B, ctrl);
    case GLFW_KEY_J: return ReviewInput::press(K::J, ctrl);
    case GLFW_KEY_Q: return ReviewInput::press(K::Q, ctrl);
    case GLFW_KEY_U: return ReviewInput::press(K::U, ctrl);
    case GLFW_KEY_F: return ReviewInput::press(K::F, ctrl);
    case GLFW_KEY_V: return ReviewInput::press(K::V, ctrl);
    case GLFW_KEY_X: return ReviewInput::press(K::X, ctrl);
    case GLFW_KEY_Z: return ReviewInput::press(K::Z, ctrl);
    case GLFW_KEY_LEFT: return ReviewInput::press(K::Left, ctrl);
    case GLFW_KEY_RIGHT: return ReviewInput::press(K::Right, ctrl);
    case GLFW_KEY_ENTER:
    case GLFW_KEY_KP_ENTER: return ReviewInput::press(K::Enter, ctrl);
    case GLFW_KEY_ESCAPE: return ReviewInput::press(K::Escape, ctrl);
    case GLFW_KEY_BACKSPACE: return ReviewInput::press(K::Backspace, ctrl);
    default: return std::nullopt;
  }
}

// Our callbacks forward to the ImGui backend's (installed by hand, not by the backend), so that
// Ctrl+Enter in the editor reaches only us: ImGui would take it as "done" and drop the editor's
// focus and cursor, which a save that fails (invalid JSON) must keep.
void on_key(GLFWwindow* w, int key, int scancode, int action, int mods) {
  auto* in = static_cast<WindowInput*>(glfwGetWindowUserPointer(w));
  const bool ctrl_enter = (key == GLFW_KEY_ENTER || key == GLFW_KEY_KP_ENTER) && (mods & GLFW_MOD_CONTROL) != 0;
  if (!in) {
    ImGui_ImplGlfw_KeyCallback(w, key, scancode, action, mods);
    return;
  }
  if (!(in->editing && ctrl_enter)) in->key_to_imgui(w, {key, scancode, action, mods});
  if (key == GLFW_KEY_F12 && action == GLFW_PRESS) ++in->screenshots_asked;
  if (auto e = translate_key(key, action, mods)) in->pending.push_back(*e);
}

void on_char(GLFWwindow* w, unsigned int codepoint) {
  ImGui_ImplGlfw_CharCallback(w, codepoint);
  auto* in = static_cast<WindowInput*>(glfwGetWindowUserPointer(w));
  if (in) in->pending.push_back(ReviewInput::typed(static_cast<char32_t>(codepoint)));
}

// Sheet images as textures, uploaded at the size their panel shows them (as the offscreen
// renderer does) and kept for the few sheets of a frame.
class WindowTextures {
 public:
  ~WindowTextures() { clear(); }
  void clear() {
    for (auto& t : cache_) glDeleteTextures(1, &t.id);
    cache_.clear();
  }

  // `zoom` > 1: the texture holds the image at full resolution, so a zoomed view stays sharp.
  SheetTexture get(const SheetImage& image, const SheetRect& area, float zoom = 1) {
    if (image.bgr.empty() || image.bgr.depth() != CV_8U) return {};
    const int w = image.bgr.cols, h = image.bgr.rows;
    const SheetRect fit = letterbox(area, w, h);
    const int tw = zoom > 1 ? w : std::max(1, std::min(w, static_cast<int>(fit.width())));
    const int th = zoom > 1 ? h : std::max(1, std::min(h, static_cast<int>(fit.height())));
    const std::string key =
        image.key.empty() ? std::to_string(reinterpret_cast<uintptr_t>(image.bgr.data)) : image.key;
    ++clock_;
    for (auto& t : cache_)
      if (t.key == key && t.w == w && t.h == h && t.tw == tw && t.th == th) {
        t.used = clock_;
        return {reinterpret_cast<ImTextureID>(static_cast<intptr_t>(t.id)), w, h};
      }
    cv::Mat bgr = image.bgr;
    if (bgr.channels() == 1) cv::cvtColor(image.bgr, bgr, cv::COLOR_GRAY2BGR);
    if (bgr.channels() == 4) cv::cvtColor(image.bgr, bgr, cv::COLOR_BGRA2BGR);
    if (bgr.cols != tw || bgr.rows != th) {
      cv::Mat small;
      cv::resize(bgr, small, cv::Size(tw, th), 0, 0, cv::INTER_AREA);
      bgr = small;
    }
    if (!bgr.isContinuous()) bgr = bgr.clone();
    const GLuint id = upload_bgr_texture(bgr);
    cache_.push_back({key, id, w, h, tw, th, clock_});
    // Two images per frame; a few frames so back and next do not upload again.
    while (cache_.size() > 8) {
      auto oldest = std::min_element(cache_.begin(), cache_.end(), [](const auto& a, const auto& b) { return a.used < b.used; });
      glDeleteTextures(1, &oldest->id);
      cache_.erase(oldest);
    }
    return {reinterpret_cast<ImTextureID>(static_cast<intptr_t>(id)), w, h};
  }

 private:
  struct Texture {
    std::string key;
    GLuint id = 0;
    int w = 0, h = 0, tw = 0, th = 0;
    uint64_t used = 0;
  };
  std::vector<Texture> cache_;
  uint64_t clock_ = 0;
};

constexpr ImU32 rgb(unsigned r, unsigned g, unsigned b) {
  return (r << IM_COL32_R_SHIFT) | (g << IM_COL32_G_SHIFT) | (b << IM_COL32_B_SHIFT) | (255u << IM_COL32_A_SHIFT);
}
constexpr ImU32 kErrorRed = rgb(192, 0, 0);
constexpr ImU32 kOkGreen = rgb(0, 120, 55);

void begin_panel(const char* name, ImVec2 pos, ImVec2 pivot) {
  ImGui::SetNextWindowPos(pos, ImGuiCond_Always, pivot);
  ImGui::SetNextWindowBgAlpha(0.96f);
  ImGui::PushStyleVar(ImGuiStyleVar_WindowBorderSize, 1.0f);
  ImGui::PushStyleVar(ImGuiStyleVar_WindowPadding, ImVec2(12, 10));
  ImGui::Begin(name, nullptr,
               ImGuiWindowFlags_NoDecoration | ImGuiWindowFlags_AlwaysAutoResize | ImGuiWindowFlags_NoSavedSettings |
                   ImGuiWindowFlags_NoMove | ImGuiWindowFlags_NoFocusOnAppearing | ImGuiWindowFlags_NoNav);
  ImGui::PopStyleVar(2);
}

void text_line(const std::string& s, std::optional<ImU32> colour = std::nullopt) {
  if (colour) ImGui::PushStyleColor(ImGuiCol_Text, *colour);
  ImGui::TextUnformatted(s.c_str(), s.c_str() + s.size());
  if (colour) ImGui::PopStyleColor();
}

// The status line's strip under the sheet: messages go there, never over the data.
constexpr float kStatusH = 26;

ImVec2 sheet_size_in(ImVec2 window) { return ImVec2(window.x, std::max(1.0f, window.y - kStatusH)); }

// Soft-wraps `buf` to `width` pixels by turning spaces into line breaks and line breaks back into
// spaces: the length never changes, so the cursor stays where it was. Returns true if it changed.
bool reflow(char* buf, int len, float width) {
  bool changed = false;
  int line_start = 0, last_space = -1;
  for (int i = 0; i < len; ++i) {
    if (buf[i] == '\n') {
      buf[i] = ' ';
      changed = true;
    }
    if (buf[i] == ' ') {
      if (ImGui::CalcTextSize(buf + line_start, buf + i).x > width && last_space > line_start) {
        buf[last_space] = '\n';
        line_start = last_space + 1;
      }
      last_space = i;
    }
  }
  if (ImGui::CalcTextSize(buf + line_start, buf + len).x > width && last_space > line_start) buf[last_space] = '\n';
  return changed;
}

struct WrapState {
  float width = 0;
};

int wrap_callback(ImGuiInputTextCallbackData* data) {
  const auto* w = static_cast<const WrapState*>(data->UserData);
  std::string before(data->Buf, static_cast<size_t>(data->BufTextLen));
  reflow(data->Buf, data->BufTextLen, w->width);
  if (before.compare(0, before.size(), data->Buf, static_cast<size_t>(data->BufTextLen)) != 0) data->BufDirty = true;
  return 0;
}

// The editor below the pictures (which stay visible): one wrapping box per field, the checks on
// the right as they stand for the text typed so far. Returns true when no field takes keys.
bool draw_editor(ReviewController& c, const SheetLayout& L, ImVec2 sheet, ImFont* bold, bool focus, bool& edited) {
  const ImVec2 pos(0, L.text_panel.min.y - 4);
  ImGui::SetNextWindowPos(pos, ImGuiCond_Always);
  ImGui::SetNextWindowSize(ImVec2(sheet.x, sheet.y - pos.y), ImGuiCond_Always);
  ImGui::SetNextWindowBgAlpha(1.0f);
  ImGui::PushStyleVar(ImGuiStyleVar_WindowBorderSize, 1.0f);
  ImGui::Begin("##edit", nullptr, ImGuiWindowFlags_NoDecoration | ImGuiWindowFlags_NoSavedSettings | ImGuiWindowFlags_NoMove);
  ImGui::PopStyleVar();
  if (bold) ImGui::PushFont(bold);
  text_line("Edit " + c.item_id() + ": field by field");
  if (bold) ImGui::PopFont();
  ImGui::SameLine();
  text_line("   Ctrl+Enter saves a corrected version; Esc cancels; the checks run as you type");
  if (!c.edit_error().empty()) text_line(c.edit_error(), kErrorRed);
  const float checks_w = std::floor(sheet.x * 0.32f);
  ImGui::BeginChild("##edit_fields", ImVec2(sheet.x - checks_w - 24, 0), false);
  bool any_active = false;
  int n = 0;
  static WrapState wrap;
  wrap.width = ImGui::GetContentRegionAvail().x - 2 * ImGui::GetStyle().FramePadding.x - 16;
  for (auto& f : c.edit_fields()) {
    ImGui::PushID(n++);
    if (bold) ImGui::PushFont(bold);
    text_line(f.key + (f.is_string ? "" : "  (JSON)"));
    if (bold) ImGui::PopFont();
    const std::string id = "##field_" + c.item_id();
    if (f.is_string && !f.had_newline && !f.text.empty()) reflow(f.text.data(), static_cast<int>(f.text.size()), wrap.width);
    const int lines = 1 + static_cast<int>(std::count(f.text.begin(), f.text.end(), '\n'));
    const float h = ImGui::GetTextLineHeight() * static_cast<float>(lines + 1) + 2 * ImGui::GetStyle().FramePadding.y;
    if (focus && n == 1) ImGui::SetKeyboardFocusHere();
    const bool wraps = f.is_string && !f.had_newline;
    if (ImGui::InputTextMultiline(id.c_str(), &f.text, ImVec2(-1, h),
                                  wraps ? ImGuiInputTextFlags_CallbackEdit : ImGuiInputTextFlags_None,
                                  wraps ? wrap_callback : nullptr, &wrap))
      edited = true;
    any_active = any_active || ImGui::IsItemActive();
    ImGui::PopID();
  }
  ImGui::EndChild();
  ImGui::SameLine();
  ImGui::BeginChild("##edit_checks", ImVec2(checks_w, 0), true);
  if (bold) ImGui::PushFont(bold);
  text_line("Checks on this text");
  if (bold) ImGui::PopFont();
  ImGui::PushTextWrapPos(0.0f);
  if (!c.live_error().empty()) text_line("checks could not run: " + c.live_error(), kErrorRed);
  for (const auto& k : c.live_checks()) {
    std::string line = std::string(k.passed ? "PASS " : "FAIL ") + k.check;
    for (const auto& m : k.messages) line += "\n  " + m;
    text_line(line, k.passed ? kOkGreen : kErrorRed);
  }
  if (!c.live_checked() && c.live_error().empty()) text_line("(running)");
  ImGui::PopTextWrapPos();
  ImGui::EndChild();
  ImGui::End();
  return !any_active;
}

constexpr const char* kAllKeys[][2] = {
    {"P", "pass (refused when the version fails a check)"},
    {"O", "pass over failing checks: a note says why"},
    {"R", "reject: 1-6 toggle categories, Enter, an optional note, Enter"},
    {"E", "edit field by field; Ctrl+Enter saves a corrected version"},
    {"G", "ask for a regenerated draft, with a note"},
    {"U", "undo your last decision of this session (a retraction, kept in the history)"},
    {"N / Right, B / Left", "next, back"},
    {"J", "jump: an item id, a part of one (search), or a position"},
    {"F", "filter: layer= template= split= seq= status= check= mine (empty clears)"},
    {"V", "annotated view (what the model saw) / raw image"},
    {"X", "boxes on / off"},
    {"wheel, drag, Z", "zoom the image under the pointer, pan it, reset"},
    {"?", "this help (Esc or ? closes it)"},
    {"Q / Esc", "quit"},
};

void draw_help(ImVec2 sheet, ImFont* bold) {
  begin_panel("##help", ImVec2(sheet.x - 12, 40), ImVec2(1, 0));
  if (bold) ImGui::PushFont(bold);
  text_line("Keys");
  if (bold) ImGui::PopFont();
  if (ImGui::BeginTable("##keys", 2, ImGuiTableFlags_SizingFixedFit)) {
    for (const auto& k : kAllKeys) {
      ImGui::TableNextRow();
      ImGui::TableNextColumn();
      if (bold) ImGui::PushFont(bold);
      text_line(k[0]);
      if (bold) ImGui::PopFont();
      ImGui::TableNextColumn();
      text_line(k[1]);
    }
    ImGui::EndTable();
  }
  ImGui::End();
}

// The status strip, the mode prompts, the help and the editor. Returns true when the editor is
// open but not taking keys (just opened, or a click went elsewhere), so the caller focuses it in
// the next frame. `edited`: a field changed this frame.
bool draw_overlay(ReviewController& c, ImVec2 window, ImFont* bold, bool focus_editor, bool& edited) {
  using Mode = ReviewController::Mode;
  const ImVec2 size = sheet_size_in(window);
  const SheetLayout L = sheet_layout(size);
  {
    ImGui::SetNextWindowPos(ImVec2(0, size.y), ImGuiCond_Always);
    ImGui::SetNextWindowSize(ImVec2(window.x, kStatusH), ImGuiCond_Always);
    ImGui::PushStyleVar(ImGuiStyleVar_WindowPadding, ImVec2(6, 4));
    ImGui::Begin("##status", nullptr,
                 ImGuiWindowFlags_NoDecoration | ImGuiWindowFlags_NoSavedSettings | ImGuiWindowFlags_NoMove |
                     ImGuiWindowFlags_NoFocusOnAppearing | ImGuiWindowFlags_NoNav | ImGuiWindowFlags_NoBringToFrontOnFocus);
    ImGui::PopStyleVar();
    if (!c.message().empty()) text_line(c.message(), c.message_is_error() ? kErrorRed : kOkGreen);
    ImGui::End();
  }
  if (c.help_shown()) draw_help(size, bold);
  // Prompts sit over the pictures, leaving the text, fields and catalog readable.
  const ImVec2 centre(size.x / 2, (L.ego_area.min.y + L.ego_area.max.y) / 2);
  auto title = [&](const std::string& s) {
    if (bold) ImGui::PushFont(bold);
    text_line(s);
    if (bold) ImGui::PopFont();
  };
  switch (c.mode()) {
    case Mode::Browse: return false;
    case Mode::Categories:
      begin_panel("##categories", centre, ImVec2(0.5f, 0.5f));
      title("Reject " + c.item_id() + ": issue categories");
      for (const auto& k : c.category_list()) {
        const bool on = c.categories().count(k.number) > 0;
        text_line(std::string(on ? "[x] " : "[ ] ") + std::to_string(k.number) + "  " + k.label,
                  on ? std::optional<ImU32>(kErrorRed) : std::nullopt);
      }
      ImGui::Spacing();
      text_line(db::issue_category_numbers() + " toggle, Enter confirms, Esc cancels");
      ImGui::End();
      return false;
    case Mode::RejectNote:
    case Mode::RegenerateNote:
    case Mode::Jump:
    case Mode::OverrideNote:
    case Mode::Filter: {
      begin_panel("##text", centre, ImVec2(0.5f, 0.5f));
      if (c.mode() == Mode::OverrideNote) {
        title("Pass " + c.item_id() + " although its checks fail");
        text_line("Why the failing checks do not matter (recorded with the pass); Enter confirms, Esc cancels");
      } else if (c.mode() == Mode::RejectNote) {
        std::string cats;
        for (int n : c.categories()) cats += (cats.empty() ? "" : ", ") + std::to_string(n);
        title("Reject " + c.item_id() + " (categories " + cats + ")");
        text_line("Note (optional); Enter commits the reject, Esc cancels");
      } else if (c.mode() == Mode::RegenerateNote) {
        title("Regenerate " + c.item_id());
        text_line("Note for the drafter; Enter queues the request, Esc cancels");
      } else if (c.mode() == Mode::Filter) {
        title("Filter the queue");
        text_line("layer=L3 template=ID split=val seq=0003 status=pending check=NAME mine; empty clears");
      } else {
        title("Jump or search");
        text_line("An item id, a part of one, or an index 1-" + std::to_string(c.size()) + "; Enter goes, Esc cancels");
      }
      ImGui::Spacing();
      ImGui::PushTextWrapPos(std::min(size.x * 0.6f, 900.0f));
      text_line("> " + c.text() + "_");
      ImGui::PopTextWrapPos();
      ImGui::End();
      return false;
    }
    case Mode::Edit: return draw_editor(c, L, size, bold, focus_editor, edited);
  }
  return false;
}

// Wheel zooms the picture under the pointer about that point, a drag pans it.
struct ZoomInput {
  int dragging = -1;  // the side a drag began on

  void update(ReviewController& c, const SheetLayout& L, const SheetTextures& t) {
    const ImGuiIO& io = ImGui::GetIO();
    const SheetRect areas[2] = {L.ego_area, L.roadside_area};
    const SheetTexture* tex[2] = {&t.ego, &t.roadside};
    auto picture = [&](int side) { return letterbox(areas[side], tex[side]->width, tex[side]->height); };
    auto inside = [&](int side) {
      const SheetRect p = picture(side);
      return tex[side]->id != nullptr && io.MousePos.x >= p.min.x && io.MousePos.x < p.max.x &&
             io.MousePos.y >= p.min.y && io.MousePos.y < p.max.y;
    };
    if (!ImGui::IsMouseDown(0)) dragging = -1;
    for (int side = 0; side < 2; ++side) {
      ReviewController::ImageView& v = c.image_view(side);
      const SheetRect p = picture(side);
      if (p.width() <= 0 || p.height() <= 0) continue;
      if (ImGui::IsMouseClicked(0) && inside(side)) dragging = side;
      const float span = 1 / v.zoom;
      if (io.MouseWheel != 0 && inside(side)) {
        const float fx = (io.MousePos.x - p.min.x) / p.width(), fy = (io.MousePos.y - p.min.y) / p.height();
        const float ux = v.cx - span / 2 + fx * span, uy = v.cy - span / 2 + fy * span;
        v.zoom = std::clamp(v.zoom * std::pow(1.25f, io.MouseWheel), 1.0f, 16.0f);
        const float s2 = 1 / v.zoom;
        v.cx = ux + s2 / 2 - fx * s2;
        v.cy = uy + s2 / 2 - fy * s2;
      }
      if (dragging == side && (io.MouseDelta.x != 0 || io.MouseDelta.y != 0)) {
        v.cx -= io.MouseDelta.x / p.width() * span;
        v.cy -= io.MouseDelta.y / p.height() * span;
      }
      const float s2 = 1 / v.zoom;
      v.cx = std::clamp(v.cx, s2 / 2, 1 - s2 / 2);
      v.cy = std::clamp(v.cy, s2 / 2, 1 - s2 / 2);
    }
  }
};

void apply_view(SheetTexture& t, const ReviewController::ImageView& v) {
  const float s = 1 / v.zoom;
  t.uv0 = ImVec2(v.cx - s / 2, v.cy - s / 2);
  t.uv1 = ImVec2(v.cx + s / 2, v.cy + s / 2);
}

// The frame just drawn, as DIR/window_N.png (written under a temporary name, then renamed).
void save_screenshot(const fs::path& dir, int n, int w, int h, FILE* log) {
  cv::Mat rgba(h, w, CV_8UC4);
  glPixelStorei(GL_PACK_ALIGNMENT, 4);
  glReadBuffer(GL_BACK);
  glReadPixels(0, 0, w, h, GL_BGRA, GL_UNSIGNED_BYTE, rgba.data);
  cv::Mat bgr;
  cv::cvtColor(rgba, bgr, cv::COLOR_BGRA2BGR);
  cv::flip(bgr, bgr, 0);
  std::error_code ec;
  fs::create_directories(dir, ec);
  const fs::path file = dir / ("window_" + std::to_string(n) + ".png");
  const fs::path part = dir / ("window_" + std::to_string(n) + ".part.png");
  if (cv::imwrite(part.string(), bgr)) fs::rename(part, file, ec);
  if (log) std::fprintf(log, "review: screenshot %s\n", file.c_str());
}

std::string sheet_pixels(const SheetData& d) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "ego %dx%d, roadside %dx%d", d.ego.bgr.cols, d.ego.bgr.rows, d.roadside.bgr.cols,
                d.roadside.bgr.rows);
  return buf;
}

// The first frames upload the textures; the figures are over the rest.
void print_frame_times(std::vector<double> ms, ImVec2 size, const std::string& images) {
  const size_t skip = std::min<size_t>(ms.size() / 10, 10);
  ms.erase(ms.begin(), ms.begin() + static_cast<std::ptrdiff_t>(skip));
  std::sort(ms.begin(), ms.end());
  auto at = [&](double p) { return ms.empty() ? 0.0 : ms[std::min(ms.size() - 1, static_cast<size_t>(p * static_cast<double>(ms.size() - 1) + 0.5))]; };
  std::printf("window_frame_ms_p50: %.2f (%zu frames at %.0fx%.0f; %s; zoom 1 and 2 alternating)\n", at(0.5), ms.size(),
              size.x, size.y, images.c_str());
  std::printf("window_frame_ms_p99: %.2f (target <= 33; max %.2f)\n", at(0.99), ms.empty() ? 0.0 : ms.back());
  std::fflush(stdout);
}

}  // namespace

int run_review_window(const ReviewWindowOptions& o) {
  FILE* log = o.log;
  auto say = [&](const std::string& s) {
    if (log) std::fprintf(log, "review: %s\n", s.c_str());
  };
  std::error_code ec;
  if (!fs::is_regular_file(o.work_db, ec)) {
    say("no work database at " + o.work_db.string());
    return 2;
  }
  std::unique_ptr<db::WorkDb> db;
  std::unique_ptr<ReviewController> controller;
  try {
    db = std::make_unique<db::WorkDb>(o.work_db, db::Durability::Full);
    const fs::path root = o.spd_root.empty() ? recorded_spd_root(*db) : o.spd_root;
    controller = std::make_unique<ReviewController>(*db, root, o);
  } catch (const std::exception& e) {
    say(e.what());
    return 2;
  }
  if (controller->size() == 0) {
    say("no items to review with this filter");
    return 0;
  }
  if (const std::string p = sheet_size_problem(o.width, o.height); !p.empty()) {
    say("window " + std::to_string(o.width) + "x" + std::to_string(o.height) + ": " + p);
    return 2;
  }

  glfwSetErrorCallback(on_glfw_error);
  if (!glfwInit()) {
    say("cannot open a window: " + g_glfw_error + " (is DISPLAY set?)");
    return 1;
  }
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
  GLFWwindow* window = glfwCreateWindow(std::max(o.width, 320), std::max(o.height, 240), "covlm review", nullptr, nullptr);
  if (!window) {
    say("cannot open a window with an OpenGL 3.3 core context: " + g_glfw_error);
    glfwTerminate();
    return 1;
  }
  glfwMakeContextCurrent(window);
  glfwSwapInterval(o.bench_frames > 0 ? 0 : 1);  // the bench times rendering, not the display's refresh

  WindowInput input;
  glfwSetWindowUserPointer(window, &input);

  IMGUI_CHECKVERSION();
  ImGuiContext* imgui = ImGui::CreateContext();
  ImGuiIO& io = ImGui::GetIO();
  io.IniFilename = nullptr;
  io.LogFilename = nullptr;
  apply_sheet_style(ImGui::GetStyle());
  ImFont* bold = add_sheet_fonts(*io.Fonts);
  ImGui_ImplGlfw_InitForOpenGL(window, false);
  glfwSetKeyCallback(window, on_key);
  glfwSetCharCallback(window, on_char);
  glfwSetMouseButtonCallback(window, ImGui_ImplGlfw_MouseButtonCallback);
  glfwSetScrollCallback(window, ImGui_ImplGlfw_ScrollCallback);
  glfwSetWindowFocusCallback(window, ImGui_ImplGlfw_WindowFocusCallback);
  glfwSetCursorEnterCallback(window, ImGui_ImplGlfw_CursorEnterCallback);
  if (!ImGui_ImplOpenGL3_Init("#version 330 core")) {
    say("ImGui_ImplOpenGL3_Init failed (needs GL 3.3)");
    ImGui_ImplGlfw_Shutdown();
    ImGui::DestroyContext(imgui);
    glfwDestroyWindow(window);
    glfwTerminate();
    return 1;
  }

  int rc = 0;
  {
    WindowTextures textures;
    std::string shown_title;
    auto mode_before = ReviewController::Mode::Browse;
    bool focus_editor = false;
    ZoomInput zoom;
    using Clock = std::chrono::steady_clock;
    Clock::time_point last_edit{};
    bool checks_due = false;
    std::vector<double> frame_ms;
    int screenshots = 0;
    while (!glfwWindowShouldClose(window) && !controller->quit()) {
      const bool bench = o.bench_frames > 0;
      // Waiting, not polling, when idle: a review window spends most of its time on one sheet.
      if (bench || input.busy() || checks_due)
        glfwPollEvents();
      else
        glfwWaitEventsTimeout(0.25);
      const auto frame_start = Clock::now();

      const std::string title = "covlm review - " + o.reviewer + " - " + controller->item_id() + " (" +
                                std::to_string(controller->index() + 1) + "/" + std::to_string(controller->size()) + ")";
      if (title != shown_title) {
        glfwSetWindowTitle(window, title.c_str());
        shown_title = title;
      }
      if (bench) {
        // Alternate between the whole pictures and a 2x zoom: both textures of each kind.
        const float z = frame_ms.size() % 2 ? 2.0f : 1.0f;
        controller->image_view(0) = {z, 0.4f + 0.001f * static_cast<float>(frame_ms.size() % 50), 0.5f};
        controller->image_view(1) = {z, 0.5f, 0.45f};
      }

      ImGui_ImplOpenGL3_NewFrame();
      ImGui_ImplGlfw_NewFrame();
      input.before_frame(window);
      ImGui::NewFrame();
      input.after_frame();
      const ImVec2 size = sheet_size_in(io.DisplaySize);
      const SheetLayout L = sheet_layout(size);
      const SheetData& sheet = controller->sheet();
      SheetTextures t;
      t.ego = textures.get(sheet.ego, L.ego_area, controller->image_view(0).zoom);
      t.roadside = textures.get(sheet.roadside, L.roadside_area, controller->image_view(1).zoom);
      t.bold = bold;
      if (controller->mode() == ReviewController::Mode::Browse && !bench) zoom.update(*controller, L, t);
      apply_view(t.ego, controller->image_view(0));
      apply_view(t.roadside, controller->image_view(1));
      SheetDrawOptions draw;
      draw.scroll_panels = true;
      draw_sheet(sheet, t, size, draw);
      bool edited = false;
      focus_editor = draw_overlay(*controller, io.DisplaySize, bold, focus_editor, edited);
      if (edited) {
        last_edit = Clock::now();
        checks_due = true;
      }
      if (checks_due && Clock::now() - last_edit > std::chrono::milliseconds(300)) {
        controller->run_live_checks();
        checks_due = false;
      }
      ImGui::Render();
      int fw = 0, fh = 0;
      glfwGetFramebufferSize(window, &fw, &fh);
      glViewport(0, 0, fw, fh);
      glClearColor(1, 1, 1, 1);
      glClear(GL_COLOR_BUFFER_BIT);
      ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
      if (input.screenshots_asked > 0 && !o.screenshot_dir.empty()) {
        input.screenshots_asked = 0;
        save_screenshot(o.screenshot_dir, ++screenshots, fw, fh, log);
      }
      glfwSwapBuffers(window);
      if (bench) {
        glFinish();
        frame_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - frame_start).count());
        if (static_cast<int>(frame_ms.size()) >= o.bench_frames) {
          print_frame_times(frame_ms, io.DisplaySize, sheet_pixels(controller->sheet()));
          break;
        }
      }

      // Input is handled after the frame, so the current item has been drawn before any key acts
      // on it, and text typed into the editor has reached ImGui before Ctrl+Enter saves it. A
      // change of item stops here: the rest waits until the new item is on screen.
      try {
        while (!input.pending.empty() && !controller->quit()) {
          const ReviewInput e = input.pending.front();
          input.pending.pop_front();
          if (controller->handle(e)) break;
        }
      } catch (const std::exception& e) {
        say(std::string("error: ") + e.what());
        rc = 1;
        break;
      }
      if (controller->mode() == ReviewController::Mode::Edit && mode_before != ReviewController::Mode::Edit) {
        // The E that opened the editor also queued its character for ImGui.
        io.InputQueueCharacters.resize(0);
        focus_editor = true;
        checks_due = true;  // the checks of the text as it is, right away
        last_edit = Clock::time_point{};
      }
      mode_before = controller->mode();
      input.editing = mode_before == ReviewController::Mode::Edit;
    }
    glfwMakeContextCurrent(window);
  }
  say(controller->progress_text());
  ImGui_ImplOpenGL3_Shutdown();
  ImGui_ImplGlfw_Shutdown();
  ImGui::DestroyContext(imgui);
  glfwDestroyWindow(window);
  glfwTerminate();
  return rc;
}

}  // namespace covlm::review
