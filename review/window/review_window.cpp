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

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <deque>
#include <map>
#include <memory>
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
#include "review/window/correction.h"

namespace covlm::review {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kKeyHelp =
    "P pass  O pass over failing checks  R reject  E edit  G regenerate  N/Right next  B/Left back  J jump  Q quit";
constexpr const char* kAuditKeyHelp = "P pass  R reject  N/Right next  B/Left back  J jump  Q quit";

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
    if (d.reviewer == reviewer_) decided_[d.item_id].insert(d.version_no);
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
  s += " | done " + std::to_string(done()) + " / " + std::to_string(queue_.size());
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
    db::record_decision(db_.conn(), d);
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
  try {
    edit_ = json::parse(v->content_json).dump(2);
  } catch (const json::exception&) {
    edit_ = v->content_json;
  }
  edit_error_.clear();
  mode_ = Mode::Edit;
  set_message("editing " + item_id() + " version " + std::to_string(v->version_no) +
                  ": Ctrl+Enter saves a corrected version, Esc cancels",
              false);
}

bool ReviewController::commit_edit() {
  json content;
  try {
    content = json::parse(edit_);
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
    set_message("no item '" + t + "'", true);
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

bool ReviewController::handle(const ReviewInput& in) {
  using K = ReviewInput::Key;
  if (in.character != 0) {
    const char32_t swallow = std::exchange(swallow_char_, 0);
    if (swallow != 0 && (in.character == swallow || in.character == swallow - 32)) return false;
    if (mode_ == Mode::RejectNote || mode_ == Mode::RegenerateNote || mode_ == Mode::Jump || mode_ == Mode::OverrideNote)
      append_utf8(text_, in.character);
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
        case K::Q:
        case K::Escape: quit_ = true; return false;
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
      if (in.key == K::Enter) {
        return mode_ == Mode::RejectNote       ? commit_reject()
               : mode_ == Mode::RegenerateNote ? commit_regeneration()
               : mode_ == Mode::OverrideNote   ? commit_override()
                                               : commit_jump();
      }
      if (in.key == K::Escape) {
        set_message(mode_ == Mode::RejectNote     ? "reject cancelled"
                    : mode_ == Mode::Jump         ? ""
                    : mode_ == Mode::OverrideNote ? "override cancelled"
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

  SheetTexture get(const SheetImage& image, const SheetRect& area) {
    if (image.bgr.empty() || image.bgr.depth() != CV_8U) return {};
    const int w = image.bgr.cols, h = image.bgr.rows;
    const SheetRect fit = letterbox(area, w, h);
    const int tw = std::max(1, std::min(w, static_cast<int>(fit.width())));
    const int th = std::max(1, std::min(h, static_cast<int>(fit.height())));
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
    while (cache_.size() > 6) {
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

// The mode prompts and the status line over the sheet; the sheet's own footer carries the
// progress and the key help. Returns true when the editor is open but not taking keys (just
// opened, or a click went elsewhere), so the caller focuses it in the next frame.
bool draw_overlay(ReviewController& c, ImVec2 size, ImFont* bold, bool focus_editor) {
  using Mode = ReviewController::Mode;
  const SheetLayout L = sheet_layout(size);
  if (!c.message().empty()) {
    begin_panel("##status", ImVec2(size.x - 8, L.footer.min.y - 4), ImVec2(1, 1));
    text_line(c.message(), c.message_is_error() ? kErrorRed : kOkGreen);
    ImGui::End();
  }
  const ImVec2 centre(size.x / 2, size.y / 2);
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
    case Mode::OverrideNote: {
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
      } else {
        title("Jump");
        text_line("An item id or an index 1-" + std::to_string(c.size()) + "; Enter goes, Esc cancels");
      }
      ImGui::Spacing();
      ImGui::PushTextWrapPos(std::min(size.x * 0.6f, 900.0f));
      text_line("> " + c.text() + "_");
      ImGui::PopTextWrapPos();
      ImGui::End();
      return false;
    }
    case Mode::Edit: {
      const ImVec2 panel(std::floor(size.x * 0.7f), std::floor(size.y * 0.75f));
      ImGui::SetNextWindowPos(centre, ImGuiCond_Always, ImVec2(0.5f, 0.5f));
      ImGui::SetNextWindowSize(panel, ImGuiCond_Always);
      ImGui::SetNextWindowBgAlpha(0.98f);
      ImGui::PushStyleVar(ImGuiStyleVar_WindowBorderSize, 1.0f);
      ImGui::Begin("##edit", nullptr,
                   ImGuiWindowFlags_NoDecoration | ImGuiWindowFlags_NoSavedSettings | ImGuiWindowFlags_NoMove);
      ImGui::PopStyleVar();
      title("Edit " + c.item_id() + ": the annotation JSON");
      text_line("Ctrl+Enter saves it as a new corrected version; Esc cancels");
      if (!c.edit_error().empty()) text_line(c.edit_error(), kErrorRed);
      if (focus_editor) ImGui::SetKeyboardFocusHere();
      // One widget id per item, so ImGui's edit state never carries one item's text to another.
      const std::string id = "##annotation_" + c.item_id();
      ImGui::InputTextMultiline(id.c_str(), &c.edit_buffer(), ImVec2(-1, -1), ImGuiInputTextFlags_AllowTabInput);
      const bool inactive = !ImGui::IsItemActive();
      ImGui::End();
      return inactive;
    }
  }
  return false;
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
  glfwSwapInterval(1);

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
    while (!glfwWindowShouldClose(window) && !controller->quit()) {
      // Waiting, not polling, when idle: a review window spends most of its time on one sheet.
      if (!input.busy())
        glfwWaitEventsTimeout(0.25);
      else
        glfwPollEvents();

      const std::string title = "covlm review - " + o.reviewer + " - " + controller->item_id() + " (" +
                                std::to_string(controller->index() + 1) + "/" + std::to_string(controller->size()) + ")";
      if (title != shown_title) {
        glfwSetWindowTitle(window, title.c_str());
        shown_title = title;
      }

      ImGui_ImplOpenGL3_NewFrame();
      ImGui_ImplGlfw_NewFrame();
      input.before_frame(window);
      ImGui::NewFrame();
      input.after_frame();
      const ImVec2 size = io.DisplaySize;
      const SheetLayout L = sheet_layout(size);
      const SheetData& sheet = controller->sheet();
      SheetTextures t;
      t.ego = textures.get(sheet.ego, L.ego_area);
      t.roadside = textures.get(sheet.roadside, L.roadside_area);
      t.bold = bold;
      draw_sheet(sheet, t, size);
      focus_editor = draw_overlay(*controller, size, bold, focus_editor);
      ImGui::Render();
      int fw = 0, fh = 0;
      glfwGetFramebufferSize(window, &fw, &fh);
      glViewport(0, 0, fw, fh);
      glClearColor(1, 1, 1, 1);
      glClear(GL_COLOR_BUFFER_BIT);
      ImGui_ImplOpenGL3_RenderDrawData(ImGui::GetDrawData());
      glfwSwapBuffers(window);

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
