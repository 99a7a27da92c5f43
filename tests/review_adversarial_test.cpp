// The decision log as a trusted record, tried as an adversarial reviewer would: forged and
// borrowed uids, retractions of someone else's or an audit decision, impossible or stale times,
// malformed files, unbounded text, rule-owned fields rewritten, untrusted copies merged. One table
// row per case with the refusal it must get (nothing is written by a refused input), then the
// behaviours that are not refusals: decision-time order, idempotent re-imports, conflicts,
// regeneration, audit exports and the sheet's long text.
#include <gtest/gtest.h>

#include <functional>
#include <fstream>
#include <sstream>

#include <imgui.h>
#include <nlohmann/json.hpp>

#include "builder/paths.h"
#include "builder/rules.h"
#include "db/audit_db.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/review_files.h"
#include "db/review_retractions.h"
#include "db/work_db.h"
#include "review/sheet/sheet.h"
#include "review/window/correction.h"
#include "tests/fixtures.h"
#include "tests/review_helpers.h"

namespace covlm::db {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

// The review-integrity suite's tree (one build for both).
fs::path fresh_db(const std::string& name) {
  return testing::drafted_work_db("review-integrity", testing::review_integrity_tree_options(), "adversarial-" + name);
}

int64_t count(Connection& c, const std::string& sql) { return testing::count_rows(c, sql); }

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

DecisionInput mark(const std::string& item, const std::string& reviewer, Verdict v, std::vector<std::string> cats = {}) {
  return testing::decision(item, reviewer, v, std::move(cats));
}

// The state every refusal is tried against: alice passed an L2 item, alice audited an L3 item
// of the sample (L3 only), an L4 item has a correction that fails its checks.
struct Scene {
  fs::path db, dir;
  std::string l2, l2b, l3, l4;
  Decision alice_pass, alice_audit;
};

Scene& scene() {
  static Scene s = [] {
    Scene x;
    x.db = fresh_db("table");
    x.dir = x.db.parent_path();
    WorkDb w(x.db);
    auto& c = w.conn();
    for (const char* n : {"alice", "bob", "carol"}) register_reviewer(c, n);
    x.l2 = items(c, "L2").at(0).item_id;
    x.l2b = items(c, "L2").at(1).item_id;
    x.l3 = items(c, "L3").at(0).item_id;
    x.l4 = items(c, "L4").at(0).item_id;
    x.alice_pass = record_decision(c, mark(x.l2, "alice", Verdict::Pass));
    AuditSampleOptions o;
    o.n = 100000;
    o.seed = 1;
    o.layers = {"L3"};
    draw_audit_sample(c, o);
    DecisionInput a = mark(x.l3, "alice", Verdict::Pass);
    a.audit = true;
    x.alice_audit = record_decision(c, a);
    json l4 = json::parse(current_version(c, x.l4)->content_json);
    l4["decision_reasoning"] = "Yield to [E99], which crosses ahead.";
    EXPECT_FALSE(review::save_correction(w, x.l4, "carol", l4.dump(), "").passed);
    const std::string disputed = items(c, "L3").at(1).item_id;
    for (const auto& [who, v] : {std::pair{"alice", Verdict::Pass}, std::pair{"bob", Verdict::Reject}}) {
      DecisionInput d = mark(disputed, who, v, v == Verdict::Reject ? std::vector<std::string>{"3"} : std::vector<std::string>{});
      d.audit = true;
      record_decision(c, d);
    }
    adjudicate(c, latest_audit_sample(c)->sample_id, disputed, Verdict::Pass, {}, "", "carol");
    return x;
  }();
  return s;
}

std::string write(const std::string& name, const std::string& text) {
  const fs::path p = scene().dir / name;
  std::ofstream(p, std::ios::binary) << text;
  return p.string();
}

// The refusal of importing `text` as `name` ("" when it was accepted).
std::string import_text(const std::string& name, const std::string& text, bool audit = false) {
  WorkDb w(scene().db);
  try {
    import_decision_file(w.conn(), write(name, text), "alice", audit, false);
    return "";
  } catch (const std::exception& e) {
    return e.what();
  }
}

std::string row(json j) { return j.dump() + "\n"; }

json exported(const Decision& d) {
  return json::parse(decisions_text({d}, "jsonl"));
}

std::function<void(Connection&)> sql(const std::string& text) {
  return [text](Connection& c) { c.exec(text); };
}

std::string attempt(const std::function<void(WorkDb&)>& f) {
  WorkDb w(scene().db);
  try {
    f(w);
    return "";
  } catch (const std::exception& e) {
    return e.what();
  }
}

// A checkout of the scene changed by `edit`, merged back: the refusals, one a line.
std::string merge_edited(const std::string& name, const std::function<void(Connection&)>& edit) {
  const fs::path copy = scene().dir / (name + ".db");
  fs::remove(copy);
  {
    WorkDb w(scene().db);
    checkout_copy(w.conn(), copy.string());
  }
  {
    WorkDb w(copy);
    edit(w.conn());
  }
  WorkDb w(scene().db);
  try {
    const MergeReport r = merge_decisions(w.conn(), copy.string());
    std::string out;
    for (const auto& m : r.refused) out += m + "\n";
    return out;
  } catch (const std::exception& e) {
    return e.what();
  }
}

struct Case {
  const char* name;
  std::function<std::string()> run;  // the refusal, "" when accepted
  const char* expected;              // a part of the refusal
};

std::vector<Case> cases() {
  const Scene& s = scene();
  const std::string today = s.alice_pass.decided_at;
  return {
      {"bob retracts alice's pass through a row naming her uid",
       [=] {
         json j = exported(s.alice_pass);
         j["reviewer"] = "bob";
         j["item_id"] = s.l2b;
         j.erase("content_sha256");
         j.erase("version");
         j["retracted_at"] = today;
         return import_text("retract-other.jsonl", row(j));
       },
       "field 'uid':"},
      {"a forged row reuses alice's uid",
       [=] {
         json j = exported(s.alice_pass);
         j["verdict"] = "reject";
         j["categories"] = {"1"};
         return import_text("forged-uid.jsonl", row(j));
       },
       "is not this decision's"},
      {"a retraction of an audit decision (db path)",
       [=] {
         return attempt([&](WorkDb& w) {
           append_retraction(w.conn(), {s.alice_audit.uid, s.l3, "alice", today, "import"});
         });
       },
       "audit decisions are never retracted"},
      {"a retraction by another reviewer (db path)",
       [=] {
         return attempt(
             [&](WorkDb& w) { append_retraction(w.conn(), {s.alice_pass.uid, s.l2, "bob", today, "import"}); });
       },
       "only alice may retract it, not bob"},
      {"a retraction naming another item (db path)",
       [=] {
         return attempt(
             [&](WorkDb& w) { append_retraction(w.conn(), {s.alice_pass.uid, s.l2b, "alice", today, "import"}); });
       },
       "it names item"},
      {"an audit row imported with retracted_at",
       [=] {
         json j = exported(s.alice_audit);
         j["retracted_at"] = today;
         return import_text("audit-retract.jsonl", row(j), true);
       },
       "are never retracted"},
      {"retracted_at before decided_at",
       [=] {
         return import_text("retract-early.jsonl",
                            row({{"item_id", s.l2b}, {"verdict", "pass"}, {"decided_at", today},
                                 {"retracted_at", "2020-01-01T00:00:00Z"}}));
       },
       "is before the decision"},
      {"retracted_at of \"garbage\"",
       [=] {
         return import_text("retract-garbage.jsonl", row({{"item_id", s.l2b}, {"verdict", "pass"},
                                                          {"decided_at", today}, {"retracted_at", "garbage"}}));
       },
       "field 'retracted_at': 'garbage'"},
      {"decided_at 0000-01-01",
       [=] {
         return import_text("year0.jsonl",
                            row({{"item_id", s.l2}, {"verdict", "reject"}, {"categories", "1"},
                                 {"decided_at", "0000-01-01T00:00:00Z"}}));
       },
       "no such date"},
      {"decided_at before the version was written (a 2020 row on today's text)",
       [=] {
         return import_text("stale.jsonl", row({{"item_id", s.l4}, {"verdict", "reject"}, {"categories", "1"},
                                                {"decided_at", "2020-06-01T00:00:00Z"}}));
       },
       "is before version 2 of"},
      {"decided_at in the future",
       [=] {
         return import_text("future.jsonl",
                            row({{"item_id", s.l2}, {"verdict", "pass"}, {"decided_at", "2999-01-01T00:00:00Z"}}));
       },
       "is in the future"},
      {"decided_at \"not a date\"",
       [=] {
         return import_text("nodate.jsonl", row({{"item_id", s.l2}, {"verdict", "pass"}, {"decided_at", "not a date"}}));
       },
       "expected an RFC 3339 UTC time"},
      {"decided_at 2025-02-30T25:61:61Z",
       [=] {
         return import_text("feb30.jsonl",
                            row({{"item_id", s.l2}, {"verdict", "pass"}, {"decided_at", "2025-02-30T25:61:61Z"}}));
       },
       "no such date"},
      {"decided_at 12345",
       [=] { return import_text("number.jsonl", row({{"item_id", s.l2}, {"verdict", "pass"}, {"decided_at", 12345}})); },
       "expected an RFC 3339 UTC time"},
      {"decided_at with a local offset",
       [=] {
         return import_text("offset.jsonl", row({{"item_id", s.l2}, {"verdict", "pass"},
                                                 {"decided_at", "2026-01-01T10:00:00+02:00"}}));
       },
       "not UTC"},
      {"uid \"x\"",
       [=] {
         return import_text("uid-x.jsonl",
                            row({{"item_id", s.l2b}, {"verdict", "pass"}, {"decided_at", today}, {"uid", "x"}}));
       },
       "field 'uid': x is not this decision's"},
      {"--override-checks \" \" on a failing version",
       [=] {
         return attempt([&](WorkDb& w) {
           DecisionInput d = mark(s.l4, "bob", Verdict::Pass);
           d.override_checks = " ";
           record_decision(w.conn(), d);
         });
       },
       "a pass needs --override-checks"},
      {"a 100,000-character note",
       [=] {
         return import_text("long-note.jsonl", row({{"item_id", s.l2b}, {"verdict", "pass"}, {"note", std::string(100000, 'n')}}));
       },
       "100000 characters, the limit is 2000"},
      {"a CSV with a duplicate verdict column",
       [=] { return import_text("dup.csv", "item_id,verdict,verdict\n" + s.l2b + ",reject,pass\n"); },
       "dup.csv:1: header: column 'verdict' appears twice"},
      {"a CSV with an unterminated quote",
       [=] { return import_text("open.csv", "item_id,verdict,note\n" + s.l2b + ",pass,\"never closed\n"); },
       "open.csv:2: a quoted field is never closed"},
      {"a CSV field ab\"cd",
       [=] { return import_text("stray.csv", "item_id,verdict,note\n" + s.l2b + ",pass,ab\"cd\n"); },
       "stray.csv:2: a quote inside an unquoted field"},
      {"an empty CSV",
       [=] { return import_text("empty.csv", ""); },
       "empty.csv:1: empty file"},
      {"a CSV with a header and no rows",
       [=] { return import_text("header.csv", "item_id,verdict\n"); },
       "a header row and no decisions"},
      {"an unknown CSV column",
       [=] { return import_text("typo.csv", "item_id,verdcit\n" + s.l2b + ",pass\n"); },
       "unknown column 'verdcit'"},
      {"invalid UTF-8 in a CSV note",
       [=] { return import_text("latin1.csv", "item_id,verdict,note\n" + s.l2b + ",pass,caf\xE9\n"); },
       "latin1.csv:2: field 'note': not valid UTF-8"},
      {"invalid UTF-8 in a JSONL row",
       [=] { return import_text("latin1.jsonl", "{\"item_id\":\"" + s.l2b + "\",\"verdict\":\"pass\",\"note\":\"caf\xE9\"}\n"); },
       "latin1.jsonl:1: not valid UTF-8"},
      {"a JSONL row with a key given twice",
       [=] { return import_text("dupkey.jsonl", "{\"item_id\":\"" + s.l2b + "\",\"verdict\":\"reject\",\"verdict\":\"pass\"}\n"); },
       "dupkey.jsonl:1: field 'verdict' appears twice"},
      {"an empty JSONL file",
       [=] { return import_text("empty.jsonl", "\n"); },
       "empty.jsonl:1: empty file"},
      {"a second audit verdict by the same auditor",
       [=] {
         return import_text("audit-again.jsonl", row({{"item_id", s.l3}, {"verdict", "reject"}, {"categories", "2"}}), true);
       },
       "alice already gave an audit verdict on"},
      {"an adjudicator auditing the item she adjudicated",
       [=] {
         return attempt([&](WorkDb& w) {
           DecisionInput d = mark(items(w.conn(), "L3").at(1).item_id, "carol", Verdict::Pass);
           d.audit = true;
           record_decision(w.conn(), d);
         });
       },
       "carol adjudicated"},
      {"a correction rewriting an L3 question",
       [=] {
         return attempt([&](WorkDb& w) {
           json j = json::parse(current_version(w.conn(), s.l3)->content_json);
           j["question"] = "Is the sky blue?";
           review::save_correction(w, s.l3, "bob", j.dump(), "");
         });
       },
       "field 'question' is computed by the rules"},
      {"a correction changing template_id and answer_source",
       [=] {
         return attempt([&](WorkDb& w) {
           json j = json::parse(current_version(w.conn(), s.l3)->content_json);
           j["answer_source"] = "reviewer";
           review::save_correction(w, s.l3, "bob", j.dump(), "");
         });
       },
       "field 'answer_source' is computed by the rules"},
      {"a correction with a key given twice",
       [=] {
         return attempt([&](WorkDb& w) {
           std::string text = current_version(w.conn(), s.l3)->content_json;
           text.insert(1, "\"reason\":\"first\",");
           review::save_correction(w, s.l3, "bob", text, "");
         });
       },
       "field 'reason' is given twice"},
      {"a correction with a 20,000-character field",
       [=] {
         return attempt([&](WorkDb& w) {
           json j = json::parse(current_version(w.conn(), s.l3)->content_json);
           j["reason"] = std::string(20000, 'r');
           review::save_correction(w, s.l3, "bob", j.dump(), "");
         });
       },
       "field 'reason': 20000 characters, the limit is 4000"},
      {"merge of a copy whose decision uid was edited",
       [=] { return merge_edited("m-uid", sql("UPDATE decisions SET note = 'edited' WHERE reviewer = 'alice' AND audit = 0")); },
       "its uid is not its content's"},
      {"merge of a copy where bob retracts alice's pass",
       [=] {
         return merge_edited("m-retract", sql("INSERT INTO decision_retractions(decision_uid, item_id, reviewer, "
                                              "retracted_at, source) SELECT uid, item_id, 'bob', '" + today +
                                              "', 'window' FROM decisions WHERE reviewer = 'alice' AND audit = 0"));
       },
       "only alice may retract it, not bob"},
      {"merge of an audit decision on an item in no sample",
       [=] {
         // Written into the copy as the toolkit would have, had the item been sampled there.
         return merge_edited("m-audit", [&](Connection& c) {
           Decision d = s.alice_pass;
           d.reviewer = "bob";
           d.audit = true;
           d.uid = decision_uid(d);
           Statement ins(c, "INSERT INTO decisions(uid, item_id, version_no, reviewer, round, verdict, categories, note, "
                            "source, decided_at, audit, content_sha256, override_checks) "
                            "VALUES(?, ?, 1, 'bob', 1, 'pass', '[]', '', 'mark', ?, 1, ?, '')");
           ins.bind(1, d.uid).bind(2, d.item_id).bind(3, d.decided_at).bind(4, d.content_sha256).run();
         });
       },
       "an audit decision on an item in no audit sample"},
      {"merge of a copy with a near-duplicate reviewer name",
       [=] {
         return merge_edited("m-name", [&](Connection& c) {
           register_reviewer(c, "alicee", /*allow_similar=*/true);
           record_decision(c, mark(s.l2b, "alicee", Verdict::Pass));
         });
       },
       "is close to the registered 'alice'"},
      {"merge of a copy built from other source data",
       [=] { return merge_edited("m-tree", sql("UPDATE stage_progress SET digest = 'other' WHERE stage = 'keyframes'")); },
       "was built from other source data"},
      {"merge of a copy built with other rules",
       [=] { return merge_edited("m-rules", sql("UPDATE meta SET value = 'other' WHERE key = 'rules_sha256'")); },
       "built with other rules or templates"},
  };
}

TEST(ReviewAdversarial, EveryForgedStaleOrUnboundedInputIsRefusedByName) {
  int64_t decisions_before = 0, retractions_before = 0, versions_before = 0;
  {
    WorkDb w(scene().db);
    decisions_before = count(w.conn(), "SELECT COUNT(*) FROM decisions");
    retractions_before = count(w.conn(), "SELECT COUNT(*) FROM decision_retractions");
    versions_before = count(w.conn(), "SELECT COUNT(*) FROM item_versions");
  }
  for (const Case& c : cases()) {
    SCOPED_TRACE(c.name);
    const std::string got = c.run();
    EXPECT_NE(got.find(c.expected), std::string::npos) << "refusal: " << (got.empty() ? "(accepted)" : got);
  }
  // Refused means nothing written.
  WorkDb w(scene().db);
  EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM decisions"), decisions_before);
  EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM decision_retractions"), retractions_before);
  EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM item_versions"), versions_before);
  EXPECT_EQ(item_status(w.conn(), scene().l2)->status, "pass");  // alice's pass stands
}

// ---------------------------------------------------------------------------------------------
// Behaviours

TEST(ReviewAdversarial, DecisionTimeOrdersTheVerdictsAndReimportsAddNothing) {
  const fs::path p = fresh_db("order");
  WorkDb w(p);
  auto& c = w.conn();
  register_reviewer(c, "alice");
  const std::string l2 = items(c, "L2").at(0).item_id, l2b = items(c, "L2").at(1).item_id;
  const fs::path csv = p.parent_path() / "undated.csv";
  std::ofstream(csv) << "item_id,verdict,categories\n" << l2 << ",reject,1\n";
  import_decision_file(c, csv.string(), "alice", false, false);
  ASSERT_EQ(item_status(c, l2)->status, "reject");
  record_decision(c, mark(l2, "alice", Verdict::Pass));  // alice changes her mind, live
  ASSERT_EQ(item_status(c, l2)->status, "pass");
  // The same undated row again, now second and beside a new one: the old reject is not new.
  std::ofstream(csv) << "item_id,verdict,categories\n" << l2b << ",pass,\n" << l2 << ",reject,1\n";
  const ImportReport r = import_decision_file(c, csv.string(), "alice", false, false);
  EXPECT_EQ(r.imported, 1);
  EXPECT_EQ(r.already_present, 1);
  EXPECT_EQ(item_status(c, l2)->status, "pass");
  // A dated reject older than the pass arrives last: the pass is still the latest, and the two
  // records disagreeing is a conflict for alice to settle.
  const std::string pass_at = decisions(c, l2).back().decided_at;
  std::string created;
  {
    Statement cs(c, "SELECT created_at FROM item_versions WHERE item_id = ? AND version_no = 1");
    cs.bind(1, l2);
    ASSERT_TRUE(cs.step());
    created = cs.text(0);
  }
  const fs::path jsonl = p.parent_path() / "old.jsonl";
  std::ofstream(jsonl) << json{{"item_id", l2}, {"verdict", "reject"}, {"categories", "2"}, {"decided_at", created}}.dump()
                       << "\n";
  import_decision_file(c, jsonl.string(), "alice", false, false);
  ASSERT_LT(created, pass_at);
  EXPECT_EQ(item_status(c, l2)->status, "conflict");
  const ReviewSummary sum = review_summary(c);
  ASSERT_EQ(sum.conflicts.size(), 1u);
  EXPECT_NE(sum.conflicts[0].find("reviewer alice: pass here, reject imported"), std::string::npos) << sum.conflicts[0];
  record_decision(c, mark(l2, "alice", Verdict::Pass));  // she judges it again
  EXPECT_EQ(item_status(c, l2)->status, "pass");
  // Re-importing the export, in reverse order, adds nothing and keeps every uid.
  std::string text = decisions_text(decisions(c), "jsonl");
  std::vector<std::string> lines;
  std::stringstream ss(text);
  for (std::string l; std::getline(ss, l);) lines.insert(lines.begin(), l);
  std::ofstream out(p.parent_path() / "reversed.jsonl");
  for (const auto& l : lines) out << l << "\n";
  out.close();
  const ImportReport again = import_decision_file(c, (p.parent_path() / "reversed.jsonl").string(), "", false, false);
  EXPECT_EQ(again.imported, 0);
  EXPECT_EQ(again.already_present, static_cast<int64_t>(lines.size()));
}

TEST(ReviewAdversarial, UidsAreContentAndTheMigrationRecomputesThem) {
  const fs::path p = fresh_db("uids");
  std::string uid;
  {
    WorkDb w(p);
    register_reviewer(w.conn(), "alice");
    const Decision d = record_decision(w.conn(), mark(items(w.conn(), "L2").at(0).item_id, "alice", Verdict::Pass));
    EXPECT_EQ(d.uid, decision_uid(d));
    uid = d.uid;
    retract_decision(w.conn(), d.uid, "alice");
    // As an older toolkit stored it: another uid, and the schema before content uids.
    w.conn().exec("PRAGMA foreign_keys = OFF; UPDATE decisions SET uid = 'old'; "
                  "UPDATE decision_retractions SET decision_uid = 'old';");
    w.conn().set_user_version(7);
  }
  WorkDb w(p);
  const auto ds = decisions(w.conn());
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].uid, uid);
  EXPECT_FALSE(ds[0].retracted_at.empty());  // the retraction followed its decision
}

TEST(ReviewAdversarial, AuditRowsCarryTheirFlagAndCsvCellsAreNeverFormulas) {
  const fs::path p = fresh_db("flags");
  const fs::path fresh = p.parent_path() / "flags-fresh.db";
  std::string l3;
  {
    WorkDb w(p);
    register_reviewer(w.conn(), "alice");
    l3 = items(w.conn(), "L3").at(0).item_id;
    AuditSampleOptions o;
    o.n = 100000;
    o.layers = {"L3"};
    draw_audit_sample(w.conn(), o);
    checkout_copy(w.conn(), fresh.string());
    DecisionInput a = mark(l3, "alice", Verdict::Reject, {"1"});
    a.audit = true;
    a.note = "=HYPERLINK(\"http://x\")";
    record_decision(w.conn(), a);
    record_decision(w.conn(), [&] {
      DecisionInput d = mark(l3, "alice", Verdict::Reject, {"2"});
      d.note = "-1 is wrong";
      return d;
    }());
  }
  int rc = 0;
  const fs::path audit_jsonl = p.parent_path() / "audit.jsonl", csv = p.parent_path() / "main.csv";
  // Only alice has judged: the audit is open, and reading it out needs --force, which is recorded.
  std::string out = testing::run_covlm("review export-decisions --audit --work " + q(p) + " --out " + q(audit_jsonl), &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("the audit is open (sample 1: 0 of"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(audit_jsonl));
  out = testing::run_covlm("review export-decisions --audit --force --work " + q(p) + " --out " + q(audit_jsonl), &rc);
  ASSERT_EQ(rc, 0) << out;
  {
    WorkDb w(p);
    EXPECT_NE(w.meta("audit_forced_reads").value_or("").find("review export-decisions --audit --force"), std::string::npos);
  }
  ASSERT_EQ((testing::run_covlm("review export-decisions --format csv --work " + q(p) + " --out " + q(csv), &rc), rc), 0);
  std::ifstream in(csv);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_NE(text.str().find("\"'-1 is wrong\""), std::string::npos) << text.str();
  // Imported without --audit, the audit rows stay audit decisions; the CSV note comes back as written.
  WorkDb w(fresh);
  import_decision_file(w.conn(), audit_jsonl.string(), "", false, false);
  import_decision_file(w.conn(), csv.string(), "", false, false);
  const auto audit = decisions(w.conn(), "", true);
  ASSERT_EQ(audit.size(), 1u);
  EXPECT_EQ(audit[0].note, "=HYPERLINK(\"http://x\")");
  const auto review = decisions(w.conn());
  ASSERT_EQ(review.size(), 1u);
  EXPECT_EQ(review[0].note, "-1 is wrong");
}

TEST(ReviewAdversarial, RegenerationOfIdenticalTextKeepsTheRejectAndTargetsRejectedItems) {
  const fs::path p = fresh_db("regen");
  std::string l2, l2b;
  {
    WorkDb w(p);
    for (const char* n : {"alice", "carol"}) register_reviewer(w.conn(), n);
    l2 = items(w.conn(), "L2").at(0).item_id;
    l2b = items(w.conn(), "L2").at(1).item_id;
    record_decision(w.conn(), mark(l2, "alice", Verdict::Reject, {"1"}));
    record_decision(w.conn(), mark(l2b, "alice", Verdict::Pass));
    try {
      request_regenerations(w.conn(), {l2b}, "carol", "");
      ADD_FAILURE() << "a passed item was queued";
    } catch (const ReviewError& e) {
      EXPECT_NE(std::string(e.what()).find("'" + l2b + "' is pass, not rejected"), std::string::npos) << e.what();
    }
    EXPECT_THROW(request_regenerations(w.conn(), {}, "nobody", ""), ReviewError);
  }
  int rc = 0;
  const std::string out = testing::run_covlm("review regenerate --drafter offline --reviewer carol --work " + q(p), &rc);
  ASSERT_EQ(rc, 0) << out;
  WorkDb w(p);
  const auto v = current_version(w.conn(), l2);
  ASSERT_EQ(v->version_no, 2);
  ASSERT_EQ(v->content_json, item_version(w.conn(), l2, 1)->content_json);  // the offline drafter repeats itself
  EXPECT_EQ(item_status(w.conn(), l2)->status, "reject");
  EXPECT_EQ(current_version(w.conn(), l2b)->version_no, 1);
}

TEST(ReviewAdversarial, MergeRechecksTheCopysVersionsAndRefusesWhatIsNotAWorkDatabase) {
  const fs::path p = fresh_db("merge");
  const fs::path copy = p.parent_path() / "merge-copy.db", empty = p.parent_path() / "empty.db";
  std::string l4;
  {
    WorkDb w(p);
    register_reviewer(w.conn(), "alice");
    l4 = items(w.conn(), "L4").at(0).item_id;
    checkout_copy(w.conn(), copy.string());
  }
  {
    // In the copy: a correction naming an object that does not exist, its status edited to
    // passed, and passed without an override.
    WorkDb w(copy);
    json j = json::parse(current_version(w.conn(), l4)->content_json);
    j["decision_reasoning"] = "Yield to [E99], which crosses ahead.";
    EXPECT_FALSE(review::save_correction(w, l4, "alice", j.dump(), "").passed);
    w.conn().exec("UPDATE item_versions SET draft_status = 'passed' WHERE version_no = 2; "
                  "UPDATE check_results SET passed = 1;");
    record_decision(w.conn(), mark(l4, "alice", Verdict::Pass));
  }
  std::ofstream(empty).close();
  int rc = 0;
  std::string out = testing::run_covlm("review merge --work " + q(p) + " --from " + q(empty), &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("not a work database"), std::string::npos) << out;
  EXPECT_EQ(fs::file_size(empty), 0u);  // never given a schema
  out = testing::run_covlm("review merge --work " + q(p) + " --from " + q(copy), &rc);
  EXPECT_EQ(rc, 0) << out;
  WorkDb w(p);
  const auto st = item_status(w.conn(), l4);
  EXPECT_EQ(st->version_no, 2);
  EXPECT_EQ(st->draft_status, "failed_checks");  // checked here, not taken from the copy
  EXPECT_EQ(st->status, "pending");              // a pass without an override lets nothing out
}

TEST(ReviewAdversarial, FieldLimitsComeFromTheRulesFile) {
  const fs::path dir = testing::temp_dir("limits-rules");
  auto slurp = [](const fs::path& p) {
    std::ifstream in(p);
    std::stringstream ss;
    ss << in.rdbuf();
    return json::parse(ss.str());
  };
  for (const char* name : {"rules-v2.json", "rules-v3.json"}) {
    const Rules r = load_rules(templates_dir() / name);
    EXPECT_EQ(r.limits.text_field_max_chars, 4000u) << name;
    EXPECT_EQ(r.limits.note_max_chars, 2000u) << name;
    json j = slurp(templates_dir() / name);
    j.erase("limits");
    std::ofstream(dir / name) << j.dump();
    try {
      load_rules(dir / name);
      ADD_FAILURE() << name << " without limits loaded";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("field 'limits': missing"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(load_rules(templates_dir() / "rules-v1.json").limits.note_max_chars, FieldLimits{}.note_max_chars);
  json v1 = slurp(templates_dir() / "rules-v1.json");
  v1["limits"] = {{"text_field_max_chars", 10}, {"note_max_chars", 10}};
  std::ofstream(dir / "v1.json") << v1.dump();
  EXPECT_THROW(load_rules(dir / "v1.json"), std::runtime_error);
}

TEST(ReviewAdversarial, CheckoutLeavesNoFileWhenItFails) {
  const fs::path p = fresh_db("checkout");
  WorkDb w(p);
  const fs::path out = p.parent_path() / "no-such-folder" / "copy.db";
  EXPECT_ANY_THROW(checkout_copy(w.conn(), out.string()));
  EXPECT_FALSE(fs::exists(out));
  const fs::path ok = p.parent_path() / "copy.db";
  checkout_copy(w.conn(), ok.string());
  for (const auto& e : fs::directory_iterator(p.parent_path()))
    EXPECT_EQ(e.path().filename().string().find(".partial"), std::string::npos) << e.path();
  WorkDb copy(ok);
  EXPECT_GT(count(copy.conn(), "SELECT COUNT(*) FROM items"), 0);
}

}  // namespace
}  // namespace covlm::db

namespace covlm::review {
namespace {

TEST(ReviewAdversarial, SheetTextIsCutWithAMarkerAndAMegabyteFieldDrawsWithoutAsserting) {
  const std::string long_text(1 << 20, 'x');
  const std::string shown = sheet_text(long_text);
  EXPECT_EQ(shown.substr(0, kSheetTextMaxChars), std::string(kSheetTextMaxChars, 'x'));
  EXPECT_NE(shown.find("[1,044,576 more characters not shown]"), std::string::npos);
  EXPECT_EQ(sheet_text("short"), "short");
  // Cut on a character boundary: 5,000 two-byte characters keep 4,000 whole ones.
  std::string accents;
  for (int i = 0; i < 5000; ++i) accents += "\xC3\xA9";
  EXPECT_EQ(sheet_text(accents).substr(0, 8000), accents.substr(0, 8000));
  EXPECT_EQ(static_cast<unsigned char>(sheet_text(accents)[8000]), ' ');

  // A real frame of the sheet, without a GPU: Dear ImGui builds the draw lists on the CPU and
  // asserts (aborting the process) when one text call needs more than 16-bit indices.
  ImGui::CreateContext();
  ImGuiIO& io = ImGui::GetIO();
  io.DisplaySize = ImVec2(1600, 900);
  io.BackendFlags |= ImGuiBackendFlags_RendererHasVtxOffset;  // as the OpenGL 3 renderer sets
  ImFont* bold = add_sheet_fonts(*io.Fonts);
  unsigned char* pixels = nullptr;
  int w = 0, h = 0;
  io.Fonts->GetTexDataAsRGBA32(&pixels, &w, &h);
  SheetData d;
  d.item_id = "val_000001.L4";
  d.layer = "L4, version 1";
  d.status = "pending";
  d.text = {{"Scene overview", long_text}, {"Decision reasoning", std::string(40000, 'y')}};
  d.fields = {{"note", std::string(1 << 20, 'z')}};
  SheetHistoryEntry e;
  e.text = std::string(1 << 20, 'h');
  d.history = {e};
  SheetTextures t;
  t.bold = bold;
  ImGui::NewFrame();
  SheetContentHeights heights;
  draw_sheet(d, t, io.DisplaySize, {}, &heights);
  ImGui::Render();
  const ImDrawData* dd = ImGui::GetDrawData();
  ASSERT_NE(dd, nullptr);
  EXPECT_LT(dd->TotalVtxCount, 400000);  // the megabyte fields are not drawn whole
  EXPECT_GT(heights.text, 0.0f);
  ImGui::DestroyContext();
}

}  // namespace
}  // namespace covlm::review
