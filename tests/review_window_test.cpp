// The review window (review/window/review_window.h): the key handling driven directly through
// ReviewController, and the real window under Xvfb driven by synthetic key presses (xdotool),
// both checked against the decisions in the work database.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "builder/build.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/window/review_window.h"
#include "db/audit_db.h"
#include "db/review_retractions.h"
#include "review/window/correction.h"
#include "tests/fixtures.h"

namespace covlm::review {
namespace {
namespace fs = std::filesystem;
using K = ReviewInput::Key;

fs::path spd_root() { return testing::generated_tree("review-sheets", testing::review_tree_options()) / "V2X-Seq-SPD"; }

fs::path fresh_db(const std::string& name) {
  return testing::drafted_work_db("review-sheets", testing::review_tree_options(), "review-window-" + name);
}

// Three items of the first frame: its description and two QA records.
std::vector<std::string> three_items(db::WorkDb& w) {
  const std::string s = w.frames().front().sample_id;
  return {db::item_id_for(s, "L2"), db::item_id_for(s, "L3", "relative_distance_1"),
          db::item_id_for(s, "L3", "maneuver_choice")};
}

ReviewWindowOptions options_for(const fs::path& db, const std::vector<std::string>& items, const std::string& reviewer) {
  ReviewWindowOptions o;
  o.work_db = db;
  o.spd_root = spd_root();
  o.reviewer = reviewer;
  o.new_reviewer = true;
  o.item_ids = items;
  o.log = nullptr;
  return o;
}

void type(ReviewController& c, const std::string& s) {
  for (char ch : s) c.handle(ReviewInput::typed(static_cast<char32_t>(ch)));
}

std::vector<db::Decision> decisions_of(db::WorkDb& w, const std::string& reviewer, bool audit = false) {
  std::vector<db::Decision> out;
  for (auto& d : db::decisions(w.conn(), "", audit))
    if (d.reviewer == reviewer) out.push_back(std::move(d));
  return out;
}

TEST(ReviewController, PassAndRejectAreRecordedBeforeTheNextItem) {
  const fs::path path = fresh_db("controller");
  db::WorkDb w(path);
  const auto items = three_items(w);
  ReviewController c(w, spd_root(), options_for(path, items, "ana"));
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c.item_id(), items[0]);
  EXPECT_EQ(c.sheet().item_id, items[0]);
  EXPECT_NE(c.sheet().footer.find("item 1 / 3 | reviewer ana | done 0 / 3"), std::string::npos) << c.sheet().footer;

  EXPECT_TRUE(c.handle(ReviewInput::press(K::P)));
  ASSERT_EQ(decisions_of(w, "ana").size(), 1u);  // committed by the time the next item is up
  EXPECT_EQ(c.item_id(), items[1]);

  // A reject needs a category: Enter without one stays in the category step.
  c.handle(ReviewInput::press(K::R));
  c.handle(ReviewInput::typed(U'r'));
  EXPECT_EQ(c.mode(), ReviewController::Mode::Categories);
  EXPECT_FALSE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_TRUE(c.message_is_error());
  EXPECT_EQ(c.mode(), ReviewController::Mode::Categories);
  c.handle(ReviewInput::number(2));
  c.handle(ReviewInput::number(5));
  c.handle(ReviewInput::number(3));
  c.handle(ReviewInput::number(3));  // toggled off again
  c.handle(ReviewInput::number(9));  // no such category
  EXPECT_EQ(c.categories(), (std::set<int>{2, 5}));
  c.handle(ReviewInput::press(K::Enter));
  EXPECT_EQ(c.mode(), ReviewController::Mode::RejectNote);
  type(c, "box on the wrong carX");
  c.handle(ReviewInput::press(K::Backspace));
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.item_id(), items[2]);

  const auto ds = decisions_of(w, "ana");
  ASSERT_EQ(ds.size(), 2u);
  EXPECT_EQ(ds[0].item_id, items[0]);
  EXPECT_EQ(ds[0].verdict, "pass");
  EXPECT_EQ(ds[0].version_no, 1);
  EXPECT_EQ(ds[0].source, "window");
  EXPECT_EQ(ds[1].item_id, items[1]);
  EXPECT_EQ(ds[1].verdict, "reject");
  EXPECT_EQ(ds[1].categories, (std::vector<std::string>{"critical_objects", "image_grounding"}));
  EXPECT_EQ(ds[1].note, "box on the wrong car");
  EXPECT_EQ(c.done(), 2u);

  // Back shows the rejected item with its new status; Esc in a step cancels, in browsing quits.
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Left)));
  EXPECT_EQ(c.sheet().status, "reject");
  c.handle(ReviewInput::press(K::R));
  c.handle(ReviewInput::number(1));
  c.handle(ReviewInput::press(K::Escape));
  EXPECT_EQ(c.mode(), ReviewController::Mode::Browse);
  EXPECT_FALSE(c.quit());
  EXPECT_EQ(decisions_of(w, "ana").size(), 2u);
  c.handle(ReviewInput::press(K::Escape));
  EXPECT_TRUE(c.quit());
}

TEST(ReviewController, EditSavesACorrectedVersion) {
  const fs::path path = fresh_db("edit");
  db::WorkDb w(path);
  const auto items = three_items(w);
  ReviewController c(w, spd_root(), options_for(path, items, "ben"));
  c.handle(ReviewInput::press(K::E));
  ASSERT_EQ(c.mode(), ReviewController::Mode::Edit);
  nlohmann::json content = nlohmann::json::parse(c.edit_buffer());
  ASSERT_TRUE(content.contains("ego_view"));

  c.edit_buffer() = "{ not json";
  EXPECT_FALSE(c.handle(ReviewInput::press(K::Enter, true)));
  EXPECT_EQ(c.mode(), ReviewController::Mode::Edit);
  EXPECT_FALSE(c.edit_error().empty());
  EXPECT_EQ(db::current_version(w.conn(), items[0])->version_no, 1);

  content["ego_view"] = "A corrected description of the ego view.";
  c.edit_buffer() = content.dump(2);
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter, true)));
  EXPECT_EQ(c.mode(), ReviewController::Mode::Browse);
  const auto v = db::current_version(w.conn(), items[0]);
  ASSERT_TRUE(v);
  EXPECT_EQ(v->version_no, 2);
  EXPECT_EQ(v->origin, "corrected");
  EXPECT_EQ(v->author, "ben");
  EXPECT_EQ(nlohmann::json::parse(v->content_json)["ego_view"].get<std::string>(),
            "A corrected description of the ego view.");
  EXPECT_FALSE(v->checks.empty());  // the checks ran on the correction
  EXPECT_EQ(c.item_id(), items[0]);  // stays: the correction is judged next
  EXPECT_EQ(c.sheet().status, "pending");
  EXPECT_NE(c.sheet().layer.find("version 2"), std::string::npos);

  // A pass now judges version 2.
  c.handle(ReviewInput::press(K::P));
  const auto ds = decisions_of(w, "ben");
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].version_no, 2);
}

TEST(ReviewController, RegenerateJumpAndAudit) {
  const fs::path path = fresh_db("regen");
  db::WorkDb w(path);
  const auto items = three_items(w);
  ReviewController c(w, spd_root(), options_for(path, items, "cy"));
  // G's own character must not land in the note.
  c.handle(ReviewInput::press(K::G));
  c.handle(ReviewInput::typed(U'g'));
  type(c, "name the van");
  EXPECT_EQ(c.text(), "name the van");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  const auto open = db::open_regeneration_requests(w.conn());
  ASSERT_EQ(open.size(), 1u);
  EXPECT_EQ(open[0].item_id, items[0]);
  EXPECT_EQ(open[0].note, "name the van");
  EXPECT_EQ(open[0].reviewer, "cy");
  EXPECT_EQ(c.item_id(), items[1]);

  c.handle(ReviewInput::press(K::J));
  c.handle(ReviewInput::typed(U'j'));
  type(c, "3");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.item_id(), items[2]);
  c.handle(ReviewInput::press(K::J));
  type(c, items[0]);
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.item_id(), items[0]);
  c.handle(ReviewInput::press(K::J));
  type(c, "no_such_item");
  EXPECT_FALSE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_TRUE(c.message_is_error());
  EXPECT_EQ(c.item_id(), items[0]);
  EXPECT_TRUE(decisions_of(w, "cy").empty());

  // The audit records apart, on version 1, and hides the review status.
  db::AuditSampleOptions so;
  so.n = 100000;  // the whole pool
  so.seed = 1;
  so.layers = {"L2", "L3", "L4"};
  db::draw_audit_sample(w.conn(), so);
  ReviewWindowOptions ao = options_for(path, {items[1]}, "dee");
  ao.audit = true;
  ReviewController a(w, spd_root(), ao);
  EXPECT_EQ(a.sheet().status, "audit");
  a.handle(ReviewInput::press(K::R));
  a.handle(ReviewInput::number(4));
  a.handle(ReviewInput::press(K::Enter));
  a.handle(ReviewInput::press(K::Enter));
  const auto audit = decisions_of(w, "dee", true);
  ASSERT_EQ(audit.size(), 1u);
  EXPECT_TRUE(audit[0].audit);
  EXPECT_EQ(audit[0].version_no, 1);
  EXPECT_EQ(audit[0].categories, std::vector<std::string>{"action"});
  EXPECT_TRUE(decisions_of(w, "dee", false).empty());

  EXPECT_THROW({ ReviewController r(w, spd_root(), options_for(path, {"val_000000.L9"}, "cy")); }, db::ReviewError);
  EXPECT_THROW({ ReviewController r(w, spd_root(), options_for(path, items, "no spaces")); }, db::ReviewError);
}

// Everything the sheet shows as text, to look for what the blind audit must not show.
std::string sheet_words(const SheetData& d) {
  std::string s = d.item_id + "\n" + d.layer + "\n" + d.status + "\n" + d.footer + "\n";
  for (const auto& t : d.text) s += t.heading + ": " + t.body + "\n";
  for (const auto& f : d.fields) s += f.key + ": " + f.value + "\n";
  for (const auto& c : d.checks) s += c.name + ": " + c.message + "\n";
  return s;
}

TEST(ReviewController, FailingVersionPassesOnlyWithAnOverrideNote) {
  const fs::path path = fresh_db("override");
  db::WorkDb w(path);
  const auto items = three_items(w);
  db::register_reviewer(w.conn(), "ana");
  nlohmann::json bad = nlohmann::json::parse(db::current_version(w.conn(), items[0])->content_json);
  bad.erase("ego_view");
  const CorrectionResult r = save_correction(w, items[0], "ana", bad.dump(), "dropped a field");
  ASSERT_TRUE(r.checked);
  ASSERT_FALSE(r.passed);
  ReviewController c(w, spd_root(), options_for(path, {items[0]}, "ana"));
  EXPECT_FALSE(c.handle(ReviewInput::press(K::P)));
  EXPECT_TRUE(c.message_is_error());
  EXPECT_NE(c.message().find("fails its checks"), std::string::npos) << c.message();
  EXPECT_TRUE(decisions_of(w, "ana").empty());
  // O asks for the reason; Enter without one records nothing.
  c.handle(ReviewInput::press(K::O));
  c.handle(ReviewInput::typed(U'o'));
  EXPECT_EQ(c.mode(), ReviewController::Mode::OverrideNote);
  EXPECT_FALSE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_TRUE(c.message_is_error());
  EXPECT_TRUE(decisions_of(w, "ana").empty());
  type(c, "said in the roadside view");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  const auto ds = decisions_of(w, "ana");
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].verdict, "pass");
  EXPECT_EQ(ds[0].version_no, 2);
  EXPECT_EQ(ds[0].override_checks, "said in the roadside view");
  EXPECT_EQ(ds[0].content_sha256, db::content_sha256(db::item_version(w.conn(), items[0], 2)->content_json));
  EXPECT_EQ(db::item_status(w.conn(), items[0])->status, "pass");
}

TEST(ReviewController, BlindAuditShowsVersionOneOnlyWithoutEditOrOthers) {
  const fs::path path = fresh_db("blind");
  db::WorkDb w(path);
  const auto items = three_items(w);
  for (const char* n : {"bobby", "alice"}) db::register_reviewer(w.conn(), n);
  db::AuditSampleOptions so;
  so.n = 100000;
  so.seed = 3;
  so.layers = {"L2", "L3", "L4"};
  const db::AuditSample sample = db::draw_audit_sample(w.conn(), so);
  // Bobby corrects the first item and passes his version 2 in the main review.
  nlohmann::json fixed = nlohmann::json::parse(db::current_version(w.conn(), items[1])->content_json);
  fixed["reason"] = "corrected wording";
  ASSERT_TRUE(save_correction(w, items[1], "bobby", fixed.dump(), "bobby's edit").passed);
  db::DecisionInput d;
  d.item_id = items[1];
  d.reviewer = "bobby";
  db::record_decision(w.conn(), d);

  ReviewWindowOptions ao = options_for(path, {}, "alice");
  ao.audit = true;
  ReviewController a(w, spd_root(), ao);
  EXPECT_EQ(a.size(), sample.items.size());  // the sample's items when none are named
  ReviewController c(w, spd_root(), [&] {
    ReviewWindowOptions o = options_for(path, {items[1]}, "alice");
    o.audit = true;
    return o;
  }());
  const SheetData& s = c.sheet();
  EXPECT_EQ(s.status, "audit");
  EXPECT_NE(s.layer.find("version 1"), std::string::npos) << s.layer;
  const std::string words = sheet_words(s);
  EXPECT_EQ(words.find("bobby"), std::string::npos) << words;
  EXPECT_EQ(words.find("corrected"), std::string::npos) << words;
  EXPECT_EQ(s.footer.find(" E edit"), std::string::npos) << s.footer;
  // No edit, regenerate or override in the audit.
  for (const K k : {K::E, K::G, K::O}) {
    EXPECT_FALSE(c.handle(ReviewInput::press(k)));
    EXPECT_EQ(c.mode(), ReviewController::Mode::Browse);
    EXPECT_TRUE(c.message_is_error());
  }
  EXPECT_TRUE(db::open_regeneration_requests(w.conn()).empty());
  EXPECT_EQ(db::current_version(w.conn(), items[1])->version_no, 2);
  EXPECT_TRUE(c.handle(ReviewInput::press(K::P)));
  const auto ds = decisions_of(w, "alice", true);
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].version_no, 1);
  EXPECT_EQ(ds[0].content_sha256, db::content_sha256(db::item_version(w.conn(), items[1], 1)->content_json));
  EXPECT_TRUE(decisions_of(w, "alice", false).empty());
  // An item outside every sample is refused in the audit.
  db::Connection& conn = w.conn();
  conn.exec("DELETE FROM audit_items WHERE item_id = '" + items[2] + "'");
  EXPECT_THROW(
      {
        ReviewWindowOptions o = options_for(path, {items[2]}, "alice");
        o.audit = true;
        ReviewController r(w, spd_root(), o);
      },
      db::ReviewError);
}

// U takes back the newest decision of the session as an appended retraction: both decisions stay
// on record, the item's status forgets the retracted one, and the history lists it as retracted.
TEST(ReviewController, UndoAppendsARetractionShownInTheHistory) {
  const fs::path path = fresh_db("undo");
  db::WorkDb w(path);
  const auto items = three_items(w);
  ReviewController c(w, spd_root(), options_for(path, items, "ana"));
  EXPECT_TRUE(c.handle(ReviewInput::press(K::P)));
  c.handle(ReviewInput::press(K::R));
  c.handle(ReviewInput::number(2));
  c.handle(ReviewInput::press(K::Enter));
  type(c, "wrong box");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  ASSERT_EQ(c.item_id(), items[2]);
  EXPECT_EQ(db::item_status(w.conn(), items[1])->status, "reject");
  EXPECT_EQ(c.done(), 2u);

  EXPECT_TRUE(c.handle(ReviewInput::press(K::U)));
  EXPECT_EQ(c.item_id(), items[1]);  // the undone item comes on screen
  EXPECT_EQ(db::item_status(w.conn(), items[1])->status, "pending");
  EXPECT_EQ(decisions_of(w, "ana").size(), 2u);  // nothing deleted
  ASSERT_EQ(db::retractions(w.conn()).size(), 1u);
  EXPECT_EQ(db::retractions(w.conn())[0].item_id, items[1]);
  EXPECT_EQ(c.done(), 1u);
  EXPECT_EQ(c.left_for_me(), 2u);
  EXPECT_NE(c.progress_text().find("left for me 2"), std::string::npos) << c.progress_text();
  const SheetData& sheet = c.sheet();
  EXPECT_EQ(sheet.status, "pending");
  ASSERT_EQ(sheet.history.size(), 2u);  // version 1, the retracted reject
  EXPECT_NE(sheet.history[0].text.find("v1 "), std::string::npos) << sheet.history[0].text;
  EXPECT_FALSE(sheet.history[0].retracted);
  EXPECT_NE(sheet.history[1].text.find("ana: reject v1 [critical_objects] \"wrong box\""), std::string::npos)
      << sheet.history[1].text;
  EXPECT_NE(sheet.history[1].text.find("retracted"), std::string::npos) << sheet.history[1].text;
  EXPECT_TRUE(sheet.history[1].retracted);

  EXPECT_TRUE(c.handle(ReviewInput::press(K::U)));
  EXPECT_EQ(c.item_id(), items[0]);
  EXPECT_EQ(db::item_status(w.conn(), items[0])->status, "pending");
  EXPECT_FALSE(c.handle(ReviewInput::press(K::U)));
  EXPECT_NE(c.message().find("nothing to undo"), std::string::npos) << c.message();
  EXPECT_EQ(db::retractions(w.conn()).size(), 2u);
  // Only its own reviewer retracts a decision, once.
  db::register_reviewer(w.conn(), "bobby");
  const auto ds = decisions_of(w, "ana");
  EXPECT_THROW(db::retract_decision(w.conn(), ds[0].uid, "bobby"), db::ReviewError);
  EXPECT_THROW(db::retract_decision(w.conn(), ds[0].uid, "ana"), db::ReviewError);
}

// An undo made in a reviewer's offline copy comes back with `review merge`.
TEST(ReviewController, UndoInACheckedOutCopyMergesBack) {
  const fs::path path = fresh_db("undo-merge");
  const fs::path copy = testing::temp_dir("undo-merge-copy") / "copy.db";
  std::vector<std::string> items;
  {
    db::WorkDb w(path);
    items = three_items(w);
    db::register_reviewer(w.conn(), "ana");
    db::checkout_copy(w.conn(), copy.string());
  }
  {
    db::WorkDb cw(copy);
    ReviewController c(cw, spd_root(), options_for(copy, items, "ana"));
    c.handle(ReviewInput::press(K::P));
    c.handle(ReviewInput::press(K::R));
    c.handle(ReviewInput::number(2));
    c.handle(ReviewInput::press(K::Enter));
    c.handle(ReviewInput::press(K::Enter));
    EXPECT_TRUE(c.handle(ReviewInput::press(K::U)));
  }
  db::WorkDb w(path);
  const db::MergeReport r = db::merge_decisions(w.conn(), copy.string());
  EXPECT_EQ(r.appended, 2);
  EXPECT_EQ(db::retractions(w.conn()).size(), 1u);
  EXPECT_EQ(db::item_status(w.conn(), items[0])->status, "pass");
  EXPECT_EQ(db::item_status(w.conn(), items[1])->status, "pending");
  db::merge_decisions(w.conn(), copy.string());  // again: nothing new
  EXPECT_EQ(db::retractions(w.conn()).size(), 1u);
}

TEST(ReviewController, FiltersAndSearchNarrowTheQueue) {
  const fs::path path = fresh_db("filters");
  db::WorkDb w(path);
  ReviewWindowOptions o = options_for(path, {}, "ana");
  o.filter.layer = "L3";
  ReviewController c(w, spd_root(), o);
  const size_t all = c.size();
  size_t maneuver = 0;
  for (const auto& st : db::item_statuses(w.conn(), {"L3", "", "", "maneuver_choice", "", ""})) maneuver += st.version_no > 0;
  ASSERT_GT(maneuver, 1u);
  ASSERT_GT(all, maneuver);

  c.handle(ReviewInput::press(K::F));
  c.handle(ReviewInput::typed(U'f'));  // the key's own character is not typed into the field
  EXPECT_EQ(c.mode(), ReviewController::Mode::Filter);
  type(c, "template=maneuver_choice");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.size(), maneuver);
  EXPECT_NE(c.item_id().find("maneuver_choice"), std::string::npos);
  EXPECT_NE(c.progress_text().find("filter template=maneuver_choice"), std::string::npos) << c.progress_text();

  // mine: what this reviewer has not judged yet.
  EXPECT_TRUE(c.handle(ReviewInput::press(K::P)));
  c.handle(ReviewInput::press(K::F));
  type(c, " mine");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.size(), maneuver - 1);
  EXPECT_EQ(c.left_for_me(), maneuver - 1);

  // A bad term changes nothing and says what is accepted.
  c.handle(ReviewInput::press(K::F));
  for (int i = 0; i < 60; ++i) c.handle(ReviewInput::press(K::Backspace));
  type(c, "colour=red");
  EXPECT_FALSE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_TRUE(c.message_is_error());
  EXPECT_NE(c.message().find("layer, template, split, seq, status, check, mine"), std::string::npos) << c.message();
  EXPECT_EQ(c.size(), maneuver - 1);
  // status= and seq= narrow too; an empty filter gives the whole queue back.
  c.handle(ReviewInput::press(K::F));
  for (int i = 0; i < 60; ++i) c.handle(ReviewInput::press(K::Backspace));
  type(c, "status=pass");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.size(), 1u);
  c.handle(ReviewInput::press(K::F));
  for (int i = 0; i < 60; ++i) c.handle(ReviewInput::press(K::Backspace));
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_EQ(c.size(), all);

  // J searches by a part of an id.
  c.handle(ReviewInput::press(K::J));
  type(c, "risk_with_roadside");
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter)));
  EXPECT_NE(c.item_id().find("risk_with_roadside"), std::string::npos) << c.item_id();
}

TEST(ReviewController, EditorChecksTheFieldsAsTheyAreTypedWithoutSaving) {
  const fs::path path = fresh_db("live-checks");
  db::WorkDb w(path);
  const auto items = three_items(w);
  ReviewController c(w, spd_root(), options_for(path, {items[0]}, "ana"));  // the L2 description
  c.handle(ReviewInput::press(K::E));
  ASSERT_EQ(c.mode(), ReviewController::Mode::Edit);
  auto& fields = c.edit_fields();
  ASSERT_FALSE(fields.empty());
  c.run_live_checks();
  EXPECT_TRUE(c.live_checked()) << c.live_error();
  for (const auto& k : c.live_checks()) EXPECT_TRUE(k.passed) << k.check;
  // An object the frame does not have fails a check, live; nothing is stored.
  auto ego = std::find_if(fields.begin(), fields.end(), [](const auto& f) { return f.key == "ego_view"; });
  ASSERT_NE(ego, fields.end());
  ego->text += " [E99] a truck parked far away.";
  c.run_live_checks();
  EXPECT_TRUE(c.live_checked()) << c.live_error();
  EXPECT_TRUE(std::any_of(c.live_checks().begin(), c.live_checks().end(), [](const auto& k) { return !k.passed; }));
  EXPECT_EQ(db::current_version(w.conn(), items[0])->version_no, 1);
  // Soft line breaks the editor wraps with are spaces in the saved text.
  ego->text = "The ego camera shows\nthe road ahead.";
  EXPECT_TRUE(c.handle(ReviewInput::press(K::Enter, true)));
  const auto v = db::current_version(w.conn(), items[0]);
  ASSERT_EQ(v->version_no, 2);
  EXPECT_EQ(nlohmann::json::parse(v->content_json)["ego_view"], "The ego camera shows the road ahead.");
}

TEST(ReviewController, ViewKeysSwitchRawImagesAndBoxes) {
  const fs::path path = fresh_db("view-keys");
  db::WorkDb w(path);
  const auto items = three_items(w);
  ReviewController c(w, spd_root(), options_for(path, {items[1]}, "ana"));
  const std::string annotated_key = c.sheet().ego.key;
  EXPECT_NE(annotated_key.find("#annotated"), std::string::npos) << annotated_key;
  EXPECT_TRUE(c.handle(ReviewInput::press(K::V)));
  EXPECT_TRUE(c.raw_images());
  EXPECT_EQ(c.sheet().ego.key.find("#annotated"), std::string::npos);
  const size_t boxes = c.sheet().ego.boxes.size() + c.sheet().roadside.boxes.size();
  EXPECT_GT(boxes, 0u);
  EXPECT_TRUE(c.handle(ReviewInput::press(K::X)));
  EXPECT_FALSE(c.boxes_shown());
  EXPECT_EQ(c.sheet().ego.boxes.size() + c.sheet().roadside.boxes.size(), 0u);
  EXPECT_TRUE(c.handle(ReviewInput::press(K::X)));
  EXPECT_EQ(c.sheet().ego.boxes.size() + c.sheet().roadside.boxes.size(), boxes);
  c.image_view(0).zoom = 4;
  c.handle(ReviewInput::press(K::Z));
  EXPECT_EQ(c.image_view(0).zoom, 1.0f);
  c.handle(ReviewInput::typed(U'?'));
  EXPECT_TRUE(c.help_shown());
  c.handle(ReviewInput::press(K::Escape));  // closes the help, does not quit
  EXPECT_FALSE(c.help_shown());
  EXPECT_FALSE(c.quit());
}

// ---------------------------------------------------------------------------------------------
// Under Xvfb

bool on_path(const std::string& tool) {
  const char* path = std::getenv("PATH");
  std::stringstream ss(path ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(ss, dir, ':'))
    if (!dir.empty() && ::access((fs::path(dir) / tool).c_str(), X_OK) == 0) return true;
  return false;
}

struct Spawned {
  pid_t pid = -1;
  ~Spawned() { stop(); }
  void stop() {
    if (pid <= 0) return;
    ::kill(pid, SIGTERM);
    ::waitpid(pid, nullptr, 0);
    pid = -1;
  }
  // Exit code, or -1 if it did not end in time (then it is killed).
  int wait_for(double seconds) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (pid > 0) {
      int status = 0;
      const pid_t r = ::waitpid(pid, &status, WNOHANG);
      if (r == pid) {
        pid = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      if (std::chrono::steady_clock::now() > deadline) {
        ::kill(pid, SIGKILL);
        ::waitpid(pid, nullptr, 0);
        pid = -1;
        return -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }
};

// Runs argv with extra environment variables, output to `log` (appended).
pid_t spawn(const std::vector<std::string>& argv, const std::vector<std::pair<std::string, std::string>>& env,
            const fs::path& log) {
  const pid_t pid = ::fork();
  if (pid != 0) return pid;
  for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  if (fd >= 0) {
    ::dup2(fd, 1);
    ::dup2(fd, 2);
  }
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  ::execvp(args[0], args.data());
  ::_exit(127);
}

// An X server on a display number it picks itself (-displayfd), so parallel tests never race
// for one.
class Xvfb {
 public:
  explicit Xvfb(const fs::path& log) {
    int fds[2];
    if (::pipe(fds) != 0) return;
    server_.pid = spawn({"Xvfb", "-displayfd", std::to_string(fds[1]), "-screen", "0", "1920x1080x24", "-nolisten",
                         "tcp"},
                        {}, log);
    ::close(fds[1]);
    std::string number;
    pollfd p{fds[0], POLLIN, 0};
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < deadline) {
      if (::poll(&p, 1, 100) <= 0) continue;
      char ch = 0;
      if (::read(fds[0], &ch, 1) != 1) break;
      if (ch == '\n') break;
      number += ch;
    }
    ::close(fds[0]);
    if (!number.empty()) display_ = ":" + number;
  }
  const std::string& display() const { return display_; }

 private:
  Spawned server_;
  std::string display_;
};

class XdoTool {
 public:
  XdoTool(std::string display, fs::path log) : display_(std::move(display)), log_(std::move(log)) {}
  int run(std::vector<std::string> args, double timeout_s = 10) {
    args.insert(args.begin(), "xdotool");
    Spawned s;
    s.pid = spawn(args, {{"DISPLAY", display_}}, log_);
    return s.wait_for(timeout_s);
  }
  // Waits until the review window's title matches (it names the item and its place).
  bool wait_title(const std::string& regex) { return run({"search", "--sync", "--name", regex}) == 0; }
  // Focuses the window (there is no window manager, so no windowactivate), then types through
  // XTEST into whatever has the focus: real key events, as a keyboard gives. (A key command
  // chained after the search would use XSendEvent to that window instead.)
  bool keys(const std::vector<std::string>& keys) {
    std::vector<std::string> args{"key", "--delay", "60"};
    args.insert(args.end(), keys.begin(), keys.end());
    return focus() && run(args) == 0;
  }
  bool type(const std::string& text) { return focus() && run({"type", "--delay", "40", text}) == 0; }

 private:
  bool focus() { return run({"search", "--name", "^covlm review", "windowfocus", "--sync"}) == 0; }

  std::string display_;
  fs::path log_;
};

std::string file_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

constexpr const char* kChildTest = "ReviewWindowChild.RunsTheWindowWhenLaunchedByTheXvfbTest";

// The window process on `items` of the database at `path`, on display `display`, logging to
// logs/window.log; `extra` adds environment for ReviewWindowChild.
pid_t start_window_child(const std::string& display, const fs::path& path, const std::vector<std::string>& items,
                         const fs::path& logs, std::vector<std::pair<std::string, std::string>> extra = {}) {
  std::string ids;
  for (const auto& id : items) ids += (ids.empty() ? "" : ",") + id;
  std::vector<std::pair<std::string, std::string>> env{{"DISPLAY", display},
                                                       {"LIBGL_ALWAYS_SOFTWARE", "1"},
                                                       {"COVLM_REVIEW_WINDOW_DB", path.string()},
                                                       {"COVLM_REVIEW_WINDOW_SPD", spd_root().string()},
                                                       {"COVLM_REVIEW_WINDOW_ITEMS", ids}};
  env.insert(env.end(), extra.begin(), extra.end());
  return spawn({"/proc/self/exe", std::string("--gtest_filter=") + kChildTest}, env, logs / "window.log");
}

// A fresh database's first three items (as three_items gives them).
std::vector<std::string> items_of(const fs::path& path) {
  db::WorkDb w(path);
  return three_items(w);
}

// The window runs in a fresh process (this test binary again, filtered to the helper below): a
// forked copy of a process whose thread pools (OpenCV, llvmpipe) are running is not safe to
// draw in.
TEST(ReviewWindowXvfb, KeysRecordTheExpectedDecisions) {
  if (!on_path("Xvfb") || !on_path("xdotool"))
    GTEST_SKIP() << "needs Xvfb and xdotool on PATH (Debian: apt-get install xvfb xdotool)";
  const fs::path path = fresh_db("xvfb");
  const std::vector<std::string> items = items_of(path);
  const fs::path logs = testing::temp_dir("review-window-xvfb-logs");
  Xvfb x(logs / "xvfb.log");
  ASSERT_FALSE(x.display().empty()) << "Xvfb did not start: " << file_text(logs / "xvfb.log");
  Spawned window;
  window.pid = start_window_child(x.display(), path, items, logs);
  XdoTool xdo(x.display(), logs / "xdotool.log");
  auto context = [&] { return "window log:\n" + file_text(logs / "window.log") + "\nxdotool log:\n" + file_text(logs / "xdotool.log"); };

  ASSERT_TRUE(xdo.wait_title("^covlm review - xvfb-ana - .*\\(1/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"p"})) << context();
  ASSERT_TRUE(xdo.wait_title("\\(2/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"r", "2", "5", "Return"})) << context();
  ASSERT_TRUE(xdo.type("wrong box")) << context();
  ASSERT_TRUE(xdo.keys({"Return"})) << context();
  ASSERT_TRUE(xdo.wait_title("\\(3/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"b"})) << context();
  ASSERT_TRUE(xdo.wait_title("\\(2/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"q"})) << context();
  ASSERT_EQ(window.wait_for(10), 0) << context();

  db::WorkDb w(path);
  const auto ds = decisions_of(w, "xvfb-ana");
  ASSERT_EQ(ds.size(), 2u) << context();
  EXPECT_EQ(ds[0].item_id, items[0]);
  EXPECT_EQ(ds[0].verdict, "pass");
  EXPECT_TRUE(ds[0].categories.empty());
  EXPECT_EQ(ds[0].version_no, 1);
  EXPECT_EQ(ds[0].source, "window");
  EXPECT_FALSE(ds[0].audit);
  EXPECT_EQ(ds[1].item_id, items[1]);
  EXPECT_EQ(ds[1].verdict, "reject");
  EXPECT_EQ(ds[1].categories, (std::vector<std::string>{"critical_objects", "image_grounding"}));
  EXPECT_EQ(ds[1].note, "wrong box");
  EXPECT_EQ(ds[1].version_no, 1);
  EXPECT_EQ(ds[1].round, 1);
  EXPECT_EQ(db::item_status(w.conn(), items[1])->status, "reject");
  EXPECT_EQ(db::item_status(w.conn(), items[2])->status, "pending");
}

// The blind audit under Xvfb: E and G do nothing, P records an audit decision on version 1
// although a version 2 exists.
TEST(ReviewWindowXvfb, BlindAuditKeysJudgeVersionOneOnly) {
  if (!on_path("Xvfb") || !on_path("xdotool"))
    GTEST_SKIP() << "needs Xvfb and xdotool on PATH (Debian: apt-get install xvfb xdotool)";
  const fs::path path = fresh_db("xvfb-audit");
  std::string item;
  {
    db::WorkDb w(path);
    item = three_items(w)[1];
    db::register_reviewer(w.conn(), "bobby");
    db::AuditSampleOptions so;
    so.n = 100000;
    so.seed = 4;
    so.layers = {"L2", "L3", "L4"};
    db::draw_audit_sample(w.conn(), so);
    nlohmann::json fixed = nlohmann::json::parse(db::current_version(w.conn(), item)->content_json);
    fixed["reason"] = "bobby's wording";
    ASSERT_TRUE(save_correction(w, item, "bobby", fixed.dump(), "").passed);
  }
  const fs::path logs = testing::temp_dir("review-window-xvfb-audit-logs");
  Xvfb x(logs / "xvfb.log");
  ASSERT_FALSE(x.display().empty()) << "Xvfb did not start: " << file_text(logs / "xvfb.log");
  auto start_window = [&] { return start_window_child(x.display(), path, {item}, logs, {{"COVLM_REVIEW_WINDOW_AUDIT", "1"}}); };
  Spawned window;
  window.pid = start_window();
  XdoTool xdo(x.display(), logs / "xdotool.log");
  auto context = [&] { return "window log:\n" + file_text(logs / "window.log") + "\nxdotool log:\n" + file_text(logs / "xdotool.log"); };
  ASSERT_TRUE(xdo.wait_title("^covlm review - xvfb-ana - .*\\(1/1\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"e", "Escape"})) << context();  // Escape would quit: the editor must not have opened
  ASSERT_EQ(window.wait_for(10), 0) << context();
  window.pid = start_window();
  ASSERT_TRUE(xdo.wait_title("^covlm review - xvfb-ana - .*\\(1/1\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"g", "Return", "p", "q"})) << context();
  ASSERT_EQ(window.wait_for(10), 0) << context();

  db::WorkDb w(path);
  EXPECT_EQ(db::current_version(w.conn(), item)->version_no, 2);
  EXPECT_TRUE(db::open_regeneration_requests(w.conn()).empty());
  EXPECT_TRUE(decisions_of(w, "xvfb-ana", false).empty());
  const auto ds = decisions_of(w, "xvfb-ana", true);
  ASSERT_EQ(ds.size(), 1u) << context();
  EXPECT_EQ(ds[0].verdict, "pass");
  EXPECT_EQ(ds[0].version_no, 1);
  EXPECT_EQ(ds[0].source, "window");
  EXPECT_EQ(ds[0].content_sha256, db::content_sha256(db::item_version(w.conn(), item, 1)->content_json));
}

// The reviewer's tools under Xvfb: the wheel zooms the ego picture (and nothing else), Z resets
// it; a pass and a reject, then U undoes the reject (a retraction); F narrows the queue.
TEST(ReviewWindowXvfb, ZoomUndoAndFilterWithRealInput) {
  if (!on_path("Xvfb") || !on_path("xdotool"))
    GTEST_SKIP() << "needs Xvfb and xdotool on PATH (Debian: apt-get install xvfb xdotool)";
  const fs::path path = fresh_db("xvfb-tools");
  const std::vector<std::string> items = items_of(path);
  const fs::path logs = testing::temp_dir("review-window-xvfb-tools-logs");
  const fs::path shots = logs / "shots";
  Xvfb x(logs / "xvfb.log");
  ASSERT_FALSE(x.display().empty()) << "Xvfb did not start: " << file_text(logs / "xvfb.log");
  Spawned window;
  window.pid = start_window_child(x.display(), path, items, logs, {{"COVLM_REVIEW_WINDOW_SHOTS", shots.string()}});
  XdoTool xdo(x.display(), logs / "xdotool.log");
  auto context = [&] { return "window log:\n" + file_text(logs / "window.log") + "\nxdotool log:\n" + file_text(logs / "xdotool.log"); };
  auto shot = [&](int n) {
    const fs::path f = shots / ("window_" + std::to_string(n) + ".png");
    for (int i = 0; i < 200 && !fs::exists(f); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    return cv::imread(f.string());
  };
  const SheetLayout L = sheet_layout(ImVec2(1600, 900 - 26));
  auto region = [](const cv::Mat& m, const SheetRect& r) {
    return m(cv::Rect(static_cast<int>(r.min.x) + 4, static_cast<int>(r.min.y) + 4, static_cast<int>(r.width()) - 8,
                      static_cast<int>(r.height()) - 8));
  };
  auto differs = [&](const cv::Mat& a, const cv::Mat& b, const SheetRect& r) {
    return cv::norm(region(a, r), region(b, r), cv::NORM_L1) / (r.width() * r.height());
  };

  ASSERT_TRUE(xdo.wait_title("^covlm review - xvfb-ana - .*\\(1/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"F12"})) << context();
  const cv::Mat before = shot(1);
  ASSERT_FALSE(before.empty()) << context();
  const int mx = static_cast<int>((L.ego_area.min.x + L.ego_area.max.x) / 2);
  const int my = static_cast<int>((L.ego_area.min.y + L.ego_area.max.y) / 2);
  ASSERT_EQ(xdo.run({"search", "--name", "^covlm review", "mousemove", "--window", "%1", std::to_string(mx),
                     std::to_string(my)}),
            0)
      << context();
  ASSERT_EQ(xdo.run({"click", "--repeat", "4", "--delay", "80", "4"}), 0) << context();  // wheel up
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(xdo.keys({"F12"})) << context();
  const cv::Mat zoomed = shot(2);
  ASSERT_FALSE(zoomed.empty()) << context();
  EXPECT_GT(differs(before, zoomed, L.ego_area), 5.0) << "the ego picture did not zoom";
  EXPECT_LT(differs(before, zoomed, L.roadside_area), 0.5) << "the roadside picture changed too";
  EXPECT_LT(differs(before, zoomed, L.details_panel), 0.5) << "the catalog changed";
  ASSERT_TRUE(xdo.keys({"z", "F12"})) << context();
  const cv::Mat reset = shot(3);
  ASSERT_FALSE(reset.empty()) << context();
  EXPECT_LT(differs(before, reset, L.ego_area), 0.5) << "Z did not reset the zoom";

  ASSERT_TRUE(xdo.keys({"p"})) << context();
  ASSERT_TRUE(xdo.wait_title("\\(2/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"r", "2", "Return", "Return"})) << context();
  ASSERT_TRUE(xdo.wait_title("\\(3/3\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"u"})) << context();
  ASSERT_TRUE(xdo.wait_title("\\(2/3\\)$")) << context();  // the undone item is back on screen
  ASSERT_TRUE(xdo.keys({"f"})) << context();
  ASSERT_TRUE(xdo.type("template=maneuver_choice")) << context();
  ASSERT_TRUE(xdo.keys({"Return"})) << context();
  ASSERT_TRUE(xdo.wait_title("maneuver_choice \\(1/1\\)$")) << context();
  ASSERT_TRUE(xdo.keys({"q"})) << context();
  ASSERT_EQ(window.wait_for(10), 0) << context();

  db::WorkDb w(path);
  EXPECT_EQ(decisions_of(w, "xvfb-ana").size(), 2u) << context();
  const auto rs = db::retractions(w.conn());
  ASSERT_EQ(rs.size(), 1u) << context();
  EXPECT_EQ(rs[0].item_id, items[1]);
  EXPECT_EQ(db::item_status(w.conn(), items[0])->status, "pass");
  EXPECT_EQ(db::item_status(w.conn(), items[1])->status, "pending");
}

TEST(ReviewWindowChild, RunsTheWindowWhenLaunchedByTheXvfbTest) {
  const char* db = std::getenv("COVLM_REVIEW_WINDOW_DB");
  if (!db) GTEST_SKIP() << "the window process of ReviewWindowXvfb; runs only when that test starts it";
  ReviewWindowOptions o;
  o.work_db = db;
  o.spd_root = std::getenv("COVLM_REVIEW_WINDOW_SPD");
  o.reviewer = "xvfb-ana";
  o.new_reviewer = true;
  o.audit = std::getenv("COVLM_REVIEW_WINDOW_AUDIT") != nullptr;
  if (const char* shots = std::getenv("COVLM_REVIEW_WINDOW_SHOTS")) o.screenshot_dir = shots;
  std::stringstream ss(std::getenv("COVLM_REVIEW_WINDOW_ITEMS"));
  for (std::string id; std::getline(ss, id, ',');) o.item_ids.push_back(id);
  o.log = stderr;
  EXPECT_EQ(run_review_window(o), 0);
}

}  // namespace
}  // namespace covlm::review
