// Review integrity: every decision bound to the text it judged (hash and version, on every path:
// mark, import, merge), failing versions passed only with a recorded override, merges that keep
// conflicting corrections apart and report conflicts until resolved, imports that honour version
// and hash and are idempotent, the audit's rules in the db layer, registered reviewer names,
// `review status` over the filtered items, and read-only use of a read-only database.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <tuple>

#include "builder/util/sha256.h"
#include "covlm/test_paths.h"
#include "db/audit_db.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/review_files.h"
#include "db/review_retractions.h"
#include "db/work_db.h"
#include "exports/release.h"
#include "review/audit/audit_report.h"
#include "review/window/correction.h"
#include "tests/fixtures.h"
#include "tests/review_helpers.h"

namespace covlm::db {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

fs::path fresh_db(const std::string& name) {
  return testing::drafted_work_db("review-integrity", testing::review_integrity_tree_options(), "integrity-" + name);
}

int64_t count(Connection& c, const std::string& sql) { return testing::count_rows(c, sql); }

std::string run(const std::string& args, int* rc, const std::string& prefix = "") {
  return testing::run_covlm(args, rc, prefix);
}

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

DecisionInput mark(const std::string& item, const std::string& reviewer, Verdict v, std::vector<std::string> cats = {}) {
  return testing::decision(item, reviewer, v, std::move(cats));
}

std::string content_of(Connection& c, const std::string& item, int version) {
  return item_version(c, item, version)->content_json;
}

// A correction that passes the checks: the current text with its reason (L3) reworded.
std::string reworded(Connection& c, const std::string& item, const std::string& reason) {
  json j = json::parse(current_version(c, item)->content_json);
  j["reason"] = reason;
  return j.dump();
}

std::string first_item(Connection& c, const std::string& layer, size_t k = 0) { return items(c, layer).at(k).item_id; }

// ---------------------------------------------------------------------------------------------
// Hashes

TEST(ReviewIntegrity, EveryDecisionStoresTheHashOfTheTextItJudged) {
  WorkDb w(fresh_db("hash"));
  auto& c = w.conn();
  register_reviewer(c, "alice");
  const std::string item = first_item(c, "L3");
  const Decision d = record_decision(c, mark(item, "alice", Verdict::Pass));
  EXPECT_EQ(d.version_no, 1);
  EXPECT_EQ(d.content_sha256, sha256_hex(content_of(c, item, 1)));
  EXPECT_EQ(decisions(c, item).at(0).content_sha256, d.content_sha256);

  // A decision naming other text than its version's is refused and writes nothing.
  DecisionInput wrong = mark(item, "alice", Verdict::Reject, {"2"});
  wrong.content_sha256 = std::string(64, '0');
  try {
    record_decision(c, wrong);
    ADD_FAILURE() << "no error";
  } catch (const ReviewError& e) {
    EXPECT_NE(std::string(e.what()).find("judged text with SHA-256 " + std::string(64, '0')), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM decisions"), 1);
}

TEST(ReviewIntegrity, MigrationGivesExistingDecisionsTheHashOfTheirVersion) {
  const fs::path p = fresh_db("migrate");
  std::string item;
  {
    WorkDb w(p);
    auto& c = w.conn();
    register_reviewer(c, "alice");
    item = first_item(c, "L2");
    record_decision(c, mark(item, "alice", Verdict::Reject, {"1"}));
    // Back to the v4 layout: no hash or override columns, no conflicts table.
    c.exec("ALTER TABLE decisions DROP COLUMN content_sha256; ALTER TABLE decisions DROP COLUMN override_checks; "
           "DROP TABLE review_conflicts; PRAGMA user_version = 4");
  }
  WorkDb w(p);
  auto& c = w.conn();
  EXPECT_EQ(c.user_version(), kSchemaVersion);
  const auto ds = decisions(c, item);
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].content_sha256, sha256_hex(content_of(c, item, 1)));
  EXPECT_EQ(ds[0].override_checks, "");
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM review_conflicts"), 0);
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_samples"), 0);  // the audit tables are part of the schema
}

// ---------------------------------------------------------------------------------------------
// Failing checks and overrides

TEST(ReviewIntegrity, FailingCorrectionIsKeptFailingAndPassesOnlyWithAnOverride) {
  const fs::path p = fresh_db("override");
  std::string item;
  json bad;
  {
    WorkDb w(p);
    item = first_item(w.conn(), "L2");
    bad = json::parse(current_version(w.conn(), item)->content_json);
  }
  bad.erase("ego_view");  // a required field
  const fs::path file = p.parent_path() / "bad.json";
  std::ofstream(file) << bad.dump();
  const std::string db = " --work " + q(p);
  int rc = 0;
  EXPECT_EQ((run("review register alice" + db, &rc), rc), 0);
  std::string out = run("review correct " + item + db + " --reviewer alice --content " + q(file), &rc);
  EXPECT_EQ(rc, 5) << out;
  EXPECT_NE(out.find("fails its checks"), std::string::npos) << out;
  {
    WorkDb w(p);
    const auto v = current_version(w.conn(), item);
    ASSERT_TRUE(v);
    EXPECT_EQ(v->version_no, 2);
    EXPECT_EQ(v->origin, "corrected");
    EXPECT_EQ(v->author, "alice");
    EXPECT_EQ(v->draft_status, "failed_checks");
    ASSERT_FALSE(v->checks.empty());
    EXPECT_EQ(v->checks[0].check, "schema");
    EXPECT_FALSE(v->checks[0].passed);
  }
  out = run("review mark " + item + db + " --reviewer alice --pass", &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("fails its checks (schema)"), std::string::npos) << out;
  EXPECT_NE(out.find("--override-checks"), std::string::npos) << out;
  {
    WorkDb w(p);
    EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM decisions"), 0);
    EXPECT_EQ(item_status(w.conn(), item)->status, "pending");
  }
  out = run("review mark " + item + db + " --reviewer alice --pass --override-checks 'ego view said elsewhere'", &rc);
  EXPECT_EQ(rc, 0) << out;
  WorkDb w(p);
  auto& c = w.conn();
  const auto ds = decisions(c, item);
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].version_no, 2);
  EXPECT_EQ(ds[0].override_checks, "ego view said elsewhere");
  EXPECT_EQ(ds[0].content_sha256, sha256_hex(content_of(c, item, 2)));
  const auto st = item_status(c, item);
  EXPECT_EQ(st->status, "pass");
  EXPECT_EQ(st->overrides, 1);
  EXPECT_EQ(review_summary(c).overrides, 1);

  // The release counts it in its validation statistics.
  exports::ReleaseOptions o;
  o.work_db = p;
  o.out = testing::temp_dir("integrity-override-release") / "release";
  o.review_decisions = true;
  exports::write_release(o);
  std::ifstream in(o.out / "stats/validation.json");
  const json v = json::parse(in);
  EXPECT_EQ(v["check_overrides"]["by_layer"]["L2"], 1);
  EXPECT_EQ(v["check_overrides"]["items"], json::array({item}));
  EXPECT_EQ(v["manual_inspection"]["L2"]["pass"], 1);
}

TEST(ReviewIntegrity, PassingCorrectionExitsZeroAndUncheckedTextCannotBePassed) {
  const fs::path p = fresh_db("correct-ok");
  std::string item, good;
  {
    WorkDb w(p);
    item = first_item(w.conn(), "L3");
    good = reworded(w.conn(), item, "Checked against the plan.");
    register_reviewer(w.conn(), "alice");
    // Without the checks (add_correction alone) the version is unchecked, and a pass is refused.
    add_correction(w.conn(), item, "alice", good, "no checks yet");
    EXPECT_EQ(current_version(w.conn(), item)->draft_status, "unchecked");
    EXPECT_THROW(record_decision(w.conn(), mark(item, "alice", Verdict::Pass)), ReviewError);
  }
  const fs::path file = p.parent_path() / "good.json";
  std::ofstream(file) << good;
  int rc = 0;
  const std::string out = run("review correct " + item + " --work " + q(p) + " --reviewer alice --content " + q(file), &rc);
  EXPECT_EQ(rc, 0) << out;
  WorkDb w(p);
  EXPECT_EQ(current_version(w.conn(), item)->version_no, 3);
  EXPECT_EQ(current_version(w.conn(), item)->draft_status, "passed");
  EXPECT_EQ(record_decision(w.conn(), mark(item, "alice", Verdict::Pass)).version_no, 3);
}

// ---------------------------------------------------------------------------------------------
// Merge

struct Table {
  int64_t decisions, versions, conflicts;
  bool operator==(const Table&) const = default;
};
Table tables(Connection& c) {
  return {count(c, "SELECT COUNT(*) FROM decisions"), count(c, "SELECT COUNT(*) FROM item_versions"),
          count(c, "SELECT COUNT(*) FROM review_conflicts")};
}

TEST(ReviewIntegrity, MergeKeepsConflictingCorrectionsAsTheirOwnVersions) {
  const fs::path main_db = fresh_db("merge");
  const fs::path copy = main_db.parent_path() / "bob.db";
  std::string x, y, text_a, text_b;
  {
    WorkDb w(main_db);
    for (const char* n : {"alice", "bob", "dana"}) register_reviewer(w.conn(), n);
    x = first_item(w.conn(), "L3", 0);
    y = first_item(w.conn(), "L3", 1);
    checkout_copy(w.conn(), copy.string());
  }
  {
    WorkDb c(copy);
    text_b = reworded(c.conn(), x, "Bob's wording.");
    EXPECT_TRUE(review::save_correction(c, x, "bob", text_b, "bob fixed it").passed);
    record_decision(c.conn(), mark(x, "bob", Verdict::Pass));
    record_decision(c.conn(), mark(y, "dana", Verdict::Reject, {"4"}));
  }
  WorkDb w(main_db);
  auto& c = w.conn();
  text_a = reworded(c, x, "Alice's wording.");
  EXPECT_TRUE(review::save_correction(w, x, "alice", text_a, "alice fixed it").passed);
  record_decision(c, mark(x, "alice", Verdict::Pass));
  record_decision(c, mark(y, "dana", Verdict::Pass));

  const MergeReport r = merge_decisions(c, copy.string());
  // The copy's correction comes in unchecked; its checks run here (as `review merge` does).
  ASSERT_EQ(r.to_check.size(), 1u);
  EXPECT_EQ(item_version(c, x, 3)->draft_status, "unchecked");
  for (const auto& [item, no] : r.to_check) EXPECT_TRUE(review::recheck_version(w, item, no).checked);
  EXPECT_EQ(r.appended, 2);
  EXPECT_EQ(r.corrections_appended, 1);
  EXPECT_EQ(r.renumbered, 1);
  EXPECT_TRUE(r.refused.empty());
  ASSERT_EQ(r.conflicts.size(), 2u);
  // Bob's correction is version 3 here, with his pass; Alice's stays version 2 with hers.
  const auto v3 = item_version(c, x, 3);
  ASSERT_TRUE(v3);
  EXPECT_EQ(v3->author, "bob");
  EXPECT_EQ(v3->content_json, json::parse(text_b).dump());
  EXPECT_EQ(v3->draft_status, "passed");
  EXPECT_EQ(item_version(c, x, 2)->author, "alice");
  const auto ds = decisions(c, x);
  ASSERT_EQ(ds.size(), 2u);
  EXPECT_EQ(ds[0].reviewer, "alice");
  EXPECT_EQ(ds[0].version_no, 2);
  EXPECT_EQ(ds[0].content_sha256, sha256_hex(content_of(c, x, 2)));
  EXPECT_EQ(ds[1].reviewer, "bob");
  EXPECT_EQ(ds[1].version_no, 3);
  EXPECT_EQ(ds[1].round, 3);
  EXPECT_EQ(ds[1].source, "merge");
  EXPECT_EQ(ds[1].content_sha256, sha256_hex(content_of(c, x, 3)));
  EXPECT_EQ(item_status(c, x)->status, "conflict");
  EXPECT_EQ(item_status(c, y)->status, "conflict");

  // The same copy again changes nothing and reports the same conflicts.
  const Table before = tables(c);
  const MergeReport again = merge_decisions(c, copy.string());
  EXPECT_EQ(again.appended, 0);
  EXPECT_EQ(again.already_present, 2);
  EXPECT_EQ(again.corrections_appended, 0);
  EXPECT_EQ(again.conflicts, r.conflicts);
  EXPECT_EQ(tables(c), before);

  // A new decision on the current version resolves each.
  record_decision(c, mark(x, "alice", Verdict::Pass));  // on version 3
  record_decision(c, mark(y, "dana", Verdict::Pass));
  EXPECT_EQ(item_status(c, x)->status, "pass");
  EXPECT_EQ(item_status(c, y)->status, "pass");
  EXPECT_TRUE(unresolved_conflicts(c).empty());
  EXPECT_TRUE(merge_decisions(c, copy.string()).conflicts.empty());

  // A decision whose hash is not its version's text is refused by the merge, every time.
  {
    WorkDb cc(copy);
    register_reviewer(cc.conn(), "carol");
    record_decision(cc.conn(), mark(first_item(cc.conn(), "L4"), "carol", Verdict::Pass));
    cc.conn().exec("UPDATE decisions SET content_sha256 = 'feed' WHERE reviewer = 'carol'");
    // With the uid recomputed, as a careful forger would (else the uid check refuses it first).
    for (const Decision& d : decisions(cc.conn()))
      if (d.reviewer == "carol") {
        Statement u(cc.conn(), "UPDATE decisions SET uid = ? WHERE uid = ?");
        u.bind(1, decision_uid(d)).bind(2, d.uid).run();
      }
  }
  const MergeReport tampered = merge_decisions(c, copy.string());
  EXPECT_EQ(tampered.appended, 0);
  ASSERT_EQ(tampered.refused.size(), 1u);
  EXPECT_NE(tampered.refused[0].find("not that version's"), std::string::npos) << tampered.refused[0];
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM decisions WHERE reviewer = 'carol'"), 0);

  int rc = 0;
  const std::string out = run("review merge --work " + q(main_db) + " --from " + q(copy), &rc);
  EXPECT_EQ(rc, 4) << out;
  EXPECT_NE(out.find("refused: "), std::string::npos) << out;
}

// ---------------------------------------------------------------------------------------------
// Import

TEST(ReviewIntegrity, ImportOfAnExportAtVersionFourKeepsVersionAndHashAndIsIdempotent) {
  const fs::path p = fresh_db("import");
  const fs::path other = p.parent_path() / "other.db", third = p.parent_path() / "third.db";
  std::string x;
  {
    WorkDb w(p);
    register_reviewer(w.conn(), "alice");
    x = first_item(w.conn(), "L3");
    for (const char* r : {"v2", "v3", "v4"})
      ASSERT_TRUE(review::save_correction(w, x, "alice", reworded(w.conn(), x, r), r).passed);
    checkout_copy(w.conn(), other.string());
    checkout_copy(w.conn(), third.string());
    record_decision(w.conn(), mark(x, "alice", Verdict::Pass));
    record_decision(w.conn(), mark(first_item(w.conn(), "L2"), "alice", Verdict::Reject, {"1", "5"}));
  }
  const fs::path jsonl = p.parent_path() / "decisions.jsonl", csv = p.parent_path() / "decisions.csv";
  int rc = 0;
  ASSERT_EQ((run("review export-decisions --work " + q(p) + " --out " + q(jsonl), &rc), rc), 0);
  ASSERT_EQ((run("review export-decisions --format csv --work " + q(p) + " --out " + q(csv), &rc), rc), 0);
  std::vector<Decision> source;
  {
    WorkDb w(p);
    source = decisions(w.conn());
  }
  for (const auto& [db, file] : {std::pair{other, jsonl}, std::pair{third, csv}}) {
    SCOPED_TRACE(file.string());
    std::string out = run("review import " + q(file) + " --work " + q(db), &rc);
    ASSERT_EQ(rc, 0) << out;
    WorkDb w(db);
    const auto got = decisions(w.conn());
    ASSERT_EQ(got.size(), source.size());
    for (size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got[i].uid, source[i].uid);
      EXPECT_EQ(got[i].version_no, source[i].version_no);
      EXPECT_EQ(got[i].content_sha256, source[i].content_sha256);
      EXPECT_EQ(got[i].categories, source[i].categories);
      EXPECT_EQ(got[i].decided_at, source[i].decided_at);
      EXPECT_EQ(got[i].source, "import");
    }
    EXPECT_EQ(got[0].version_no, 4);
    EXPECT_EQ(got[0].content_sha256, sha256_hex(content_of(w.conn(), x, 4)));
    out = run("review import " + q(file) + " --work " + q(db), &rc);
    EXPECT_EQ(rc, 0) << out;
    EXPECT_NE(out.find("imported 0 decision(s)"), std::string::npos) << out;
    EXPECT_NE(out.find("(2 already present)"), std::string::npos) << out;
    EXPECT_EQ(decisions(w.conn()).size(), source.size());
  }
}

// An undo travels with its decision: the export marks a retracted decision, the import takes the
// retraction back with it (or adds it to the copy that already holds the decision), once.
TEST(ReviewIntegrity, AnExportedUndoStaysUndoneThroughImport) {
  const fs::path p = fresh_db("import-undo");
  const fs::path early = p.parent_path() / "early.db", fresh = p.parent_path() / "fresh.db",
                 fresh_csv = p.parent_path() / "fresh-csv.db";
  std::string l2, l3;
  std::vector<Decision> source;
  {
    WorkDb w(p);
    register_reviewer(w.conn(), "alice");
    l2 = first_item(w.conn(), "L2");
    l3 = first_item(w.conn(), "L3");
    for (const auto& copy : {fresh, fresh_csv}) checkout_copy(w.conn(), copy.string());
    record_decision(w.conn(), mark(l3, "alice", Verdict::Reject, {"1"}));
    const Decision wrong = record_decision(w.conn(), mark(l2, "alice", Verdict::Pass));
    checkout_copy(w.conn(), early.string());  // holds the pass, not yet its undo
    retract_decision(w.conn(), wrong.uid, "alice");
    source = decisions(w.conn());
    ASSERT_EQ(item_status(w.conn(), l2)->status, "pending");
  }
  ASSERT_EQ(source.size(), 2u);
  ASSERT_TRUE(source[0].retracted_at.empty());
  ASSERT_FALSE(source[1].retracted_at.empty());
  const fs::path jsonl = p.parent_path() / "d.jsonl", csv = p.parent_path() / "d.csv";
  int rc = 0;
  ASSERT_EQ((run("review export-decisions --work " + q(p) + " --out " + q(jsonl), &rc), rc), 0);
  ASSERT_EQ((run("review export-decisions --format csv --work " + q(p) + " --out " + q(csv), &rc), rc), 0);
  {
    std::ifstream in(jsonl);
    std::string first, second;
    std::getline(in, first);
    std::getline(in, second);
    EXPECT_FALSE(json::parse(first).contains("retracted_at")) << first;
    EXPECT_EQ(json::parse(second).value("retracted_at", ""), source[1].retracted_at) << second;
  }
  for (const auto& [db, file, imported] :
       {std::tuple{fresh, jsonl, 2}, std::tuple{fresh_csv, csv, 2}, std::tuple{early, jsonl, 0}}) {
    SCOPED_TRACE(db.string());
    std::string out = run("review import " + q(file) + " --work " + q(db), &rc);
    ASSERT_EQ(rc, 0) << out;
    EXPECT_NE(out.find("imported " + std::to_string(imported) + " decision(s)"), std::string::npos) << out;
    EXPECT_NE(out.find("1 retracted"), std::string::npos) << out;
    {
      WorkDb w(db);
      const auto got = decisions(w.conn());
      ASSERT_EQ(got.size(), 2u);
      EXPECT_EQ(got[1].uid, source[1].uid);
      EXPECT_EQ(got[1].retracted_at, source[1].retracted_at);
      EXPECT_TRUE(got[0].retracted_at.empty());
      EXPECT_EQ(item_status(w.conn(), l2)->status, "pending");  // the undone pass lets nothing in
      EXPECT_EQ(item_status(w.conn(), l3)->status, "reject");
    }
    out = run("review import " + q(file) + " --work " + q(db), &rc);
    EXPECT_EQ(rc, 0) << out;
    EXPECT_EQ(out.find("retracted"), std::string::npos) << out;  // once
    WorkDb w(db);
    EXPECT_EQ(retractions(w.conn()).size(), 1u);
  }
  // The audit never retracts: a row that says so is refused, and nothing is written.
  {
    std::ofstream(p.parent_path() / "audit.jsonl")
        << json{{"item_id", l2}, {"reviewer", "alice"}, {"verdict", "pass"}, {"retracted_at", "2026-12-18T00:00:00Z"}}.dump()
        << "\n";
    WorkDb w(fresh);
    try {
      import_decision_file(w.conn(), (p.parent_path() / "audit.jsonl").string(), "alice", /*audit=*/true, false);
      ADD_FAILURE() << "expected a refusal";
    } catch (const ReviewError& e) {
      EXPECT_NE(std::string(e.what()).find("audit.jsonl:1: field 'retracted_at'"), std::string::npos) << e.what();
    }
    EXPECT_EQ(decisions(w.conn(), "", /*audit=*/true).size(), 0u);
  }
}

TEST(ReviewIntegrity, ImportReportsEveryBadRowWithItsLineAndWritesNothing) {
  const fs::path p = fresh_db("import-bad");
  std::string l2, l3;
  {
    WorkDb w(p);
    for (const char* n : {"alice", "bob"}) register_reviewer(w.conn(), n);
    l2 = first_item(w.conn(), "L2");
    l3 = first_item(w.conn(), "L3");
  }
  const fs::path bad = p.parent_path() / "bad.csv";
  std::ofstream(bad) << "item_id,reviewer,verdict,categories,version,content_sha256\n"
                     << l2 << ",alice,pass,,,\n"                        // 2: fine
                     << "nope.L2,alice,pass,,,\n"                       // 3: unknown item
                     << l3 << ",alice,reject,7,,\n"                     // 4: unknown category
                     << l3 << ",bob,maybe,,,\n"                         // 5: bad verdict
                     << l3 << ",bob,pass,,9,\n"                         // 6: no such version
                     << l3 << ",bob,pass,,1," << std::string(64, 'a') << "\n"  // 7: not version 1's text
                     << l3 << ",alcie,pass,,,\n";                       // 8: unregistered name
  int rc = 0;
  const std::string out = run("review import " + q(bad) + " --work " + q(p), &rc);
  EXPECT_NE(rc, 0);
  const std::string f = bad.string();
  EXPECT_NE(out.find("6 bad row(s), nothing imported"), std::string::npos) << out;
  EXPECT_NE(out.find(f + ":3: unknown item 'nope.L2'"), std::string::npos) << out;
  EXPECT_NE(out.find(f + ":4: unknown issue category '7'"), std::string::npos) << out;
  EXPECT_NE(out.find(f + ":5: field 'verdict'"), std::string::npos) << out;
  EXPECT_NE(out.find(f + ":6: item '" + l3 + "' has no version 9"), std::string::npos) << out;
  EXPECT_NE(out.find(f + ":7: the decision on '" + l3 + "' version 1 judged text"), std::string::npos) << out;
  EXPECT_NE(out.find(f + ":8: reviewer 'alcie' is not registered (did you mean 'alice'?)"), std::string::npos) << out;
  EXPECT_EQ(out.find(f + ":2:"), std::string::npos) << out;
  {
    WorkDb w(p);
    EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM decisions"), 0);
  }
  // A spreadsheet's CSV with a byte-order mark, imported twice: one decision.
  const fs::path bom = p.parent_path() / "bom.csv";
  std::ofstream(bom) << "\xEF\xBB\xBFitem_id,reviewer,verdict,note\n" << l2 << ",alice,pass,\"fine, really\"\n";
  std::string o1 = run("review import " + q(bom) + " --work " + q(p), &rc);
  EXPECT_EQ(rc, 0) << o1;
  std::string o2 = run("review import " + q(bom) + " --work " + q(p), &rc);
  EXPECT_EQ(rc, 0) << o2;
  EXPECT_NE(o2.find("imported 0 decision(s)"), std::string::npos) << o2;
  WorkDb w(p);
  const auto ds = decisions(w.conn());
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].item_id, l2);
  EXPECT_EQ(ds[0].note, "fine, really");
  EXPECT_EQ(ds[0].content_sha256, sha256_hex(content_of(w.conn(), l2, 1)));
}

// ---------------------------------------------------------------------------------------------
// Audit rules in the db layer

AuditSampleOptions whole_pool(uint64_t seed) {
  AuditSampleOptions o;
  o.n = 100000;
  o.seed = seed;
  o.layers = {"L2", "L3", "L4"};
  return o;
}

TEST(ReviewIntegrity, AuditRulesHoldOnEveryPathAndAnAuditorCannotAdjudicateHerOwnItem) {
  WorkDb w(fresh_db("audit"));
  auto& c = w.conn();
  for (const char* n : {"alice", "bob", "carol"}) register_reviewer(c, n);
  const std::string item = first_item(c, "L3");
  DecisionInput a = mark(item, "alice", Verdict::Pass);
  a.audit = true;
  // No sample yet: an audit decision is refused.
  EXPECT_THROW(record_decision(c, a), ReviewError);
  const AuditSample s1 = draw_audit_sample(c, whole_pool(1));
  EXPECT_EQ(record_decision(c, a).version_no, 1);  // the audit's default is version 1
  // A correction exists, but the audit still judges version 1 and nothing later.
  ASSERT_TRUE(review::save_correction(w, item, "carol", reworded(c, item, "carol's"), "").passed);
  DecisionInput later = mark(item, "bob", Verdict::Reject, {"3"});
  later.audit = true;
  later.version_no = 2;
  EXPECT_THROW(record_decision(c, later), ReviewError);
  later.version_no.reset();
  const Decision b = record_decision(c, later);
  EXPECT_EQ(b.version_no, 1);
  EXPECT_EQ(b.content_sha256, sha256_hex(content_of(c, item, 1)));

  // Alice and Bob disagree; neither may settle it.
  try {
    adjudicate(c, s1.sample_id, item, Verdict::Pass, {}, "mine was right", "alice");
    ADD_FAILURE() << "alice adjudicated her own item";
  } catch (const AuditError& e) {
    EXPECT_NE(std::string(e.what()).find("alice judged '" + item + "' in the audit and cannot adjudicate it"),
              std::string::npos)
        << e.what();
  }
  EXPECT_THROW(adjudicate(c, s1.sample_id, item, Verdict::Pass, {}, "", "bob"), AuditError);
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_adjudications"), 0);
  adjudicate(c, s1.sample_id, item, Verdict::Reject, {"3"}, "bob is right", "carol");
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_adjudications WHERE adjudicator = 'carol'"), 1);

  // A new draw does not change the sample of a command without --sample.
  const AuditSample s2 = draw_audit_sample(c, whole_pool(2));
  EXPECT_NE(s2.sample_id, s1.sample_id);
  EXPECT_EQ(require_audit_sample(c).sample_id, s1.sample_id);
  audit::AuditReportOptions ro;
  ro.bootstrap_B = 50;
  EXPECT_EQ(audit::build_audit_report(c, ro).sample.sample_id, s1.sample_id);
  ro.sample_id = s2.sample_id;
  EXPECT_EQ(audit::build_audit_report(c, ro).sample.sample_id, s2.sample_id);
}

TEST(ReviewIntegrity, AuditReportNamesTheSampleItUses) {
  const fs::path p = fresh_db("audit-cli");
  {
    WorkDb w(p);
    auto& c = w.conn();
    for (const char* n : {"alice", "bob"}) register_reviewer(c, n);
    draw_audit_sample(c, whole_pool(1));
    const std::string item = first_item(c, "L3");
    for (const char* n : {"alice", "bob"}) {
      DecisionInput d = mark(item, n, Verdict::Pass);
      d.audit = true;
      record_decision(c, d);
    }
  }
  int rc = 0;
  std::string out = run("audit sample --work " + q(p) + " --seed 2 --n 5", &rc);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("keep using sample 1; pass --sample 2"), std::string::npos) << out;
  const fs::path dir = testing::temp_dir("integrity-audit-report");
  out = run("audit report --work " + q(p) + " --out " + q(dir) + " --bootstrap-b 20", &rc);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("audit report on sample 1 (of 2 drawn)"), std::string::npos) << out;
  std::ifstream in(dir / "report.json");
  EXPECT_EQ(json::parse(in)["sample"]["sample_id"], 1);
}

// ---------------------------------------------------------------------------------------------
// Reviewer names

TEST(ReviewIntegrity, UnknownAndNearDuplicateNamesNeedTheFlag) {
  const fs::path p = fresh_db("names");
  const std::string db = " --work " + q(p);
  std::string item;
  {
    WorkDb w(p);
    item = first_item(w.conn(), "L3");
  }
  int rc = 0;
  EXPECT_EQ((run("review register alice" + db, &rc), rc), 0);
  std::string out = run("review mark " + item + db + " --reviewer alcie --pass", &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("reviewer 'alcie' is not registered (did you mean 'alice'?); registered: alice"), std::string::npos)
      << out;
  out = run("review register Alice" + db, &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("reviewer 'Alice' is close to the registered 'alice'"), std::string::npos) << out;
  out = run("review register alicia" + db, &rc);  // edit distance 2
  EXPECT_NE(rc, 0) << out;
  out = run("review mark " + item + db + " --reviewer zed --pass", &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("reviewer 'zed' is not registered; registered: alice"), std::string::npos) << out;
  {
    WorkDb w(p);
    EXPECT_EQ(reviewers(w.conn()), std::vector<std::string>{"alice"});
    EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM decisions"), 0);
  }
  EXPECT_EQ((run("review register Alice --new-reviewer" + db, &rc), rc), 0);
  out = run("review mark " + item + db + " --reviewer zed --new-reviewer --pass", &rc);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_EQ((run("review mark " + item + db + " --reviewer alice --pass", &rc), rc), 0);
  WorkDb w(p);
  EXPECT_EQ(reviewers(w.conn()), (std::vector<std::string>{"Alice", "alice", "zed"}));
  EXPECT_EQ(count(w.conn(), "SELECT COUNT(*) FROM decisions"), 2);
}

// ---------------------------------------------------------------------------------------------
// review status

TEST(ReviewIntegrity, StatusSectionsFollowTheFiltersAndTheLatestDecisions) {
  const fs::path p = fresh_db("status");
  std::string l2, l3;
  {
    WorkDb w(p);
    auto& c = w.conn();
    for (const char* n : {"alice", "bob"}) register_reviewer(c, n);
    l2 = first_item(c, "L2");
    l3 = first_item(c, "L3");
    record_decision(c, mark(l2, "alice", Verdict::Reject, {"1"}));
    record_decision(c, mark(l2, "alice", Verdict::Pass));  // changed her mind
    record_decision(c, mark(l3, "bob", Verdict::Reject, {"2", "5"}));
  }
  int rc = 0;
  std::string out = run("review status --json --work " + q(p), &rc);
  ASSERT_EQ(rc, 0) << out;
  json st = json::parse(out);
  EXPECT_EQ(st["decisions_by_reviewer"], json::parse(R"({"alice": {"pass": 1}, "bob": {"reject": 1}})"));
  EXPECT_EQ(st["reject_categories"], json::parse(R"({"critical_objects": 1, "image_grounding": 1})"));
  out = run("review status --json --layer L2 --work " + q(p), &rc);
  ASSERT_EQ(rc, 0) << out;
  st = json::parse(out);
  EXPECT_EQ(st["decisions_by_reviewer"], json::parse(R"({"alice": {"pass": 1}})"));
  EXPECT_EQ(st["reject_categories"], json::object());
  EXPECT_EQ(st["by_layer_and_status"].size(), 1u);
  EXPECT_EQ(st["by_layer_and_status"]["L2"]["pass"], 1);
  out = run("review status --json --status reject --work " + q(p), &rc);
  ASSERT_EQ(rc, 0) << out;
  st = json::parse(out);
  EXPECT_EQ(st["items"], 1);
  EXPECT_EQ(st["decisions_by_reviewer"], json::parse(R"({"bob": {"reject": 1}})"));
  out = run("review status --status rejected --work " + q(p), &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("unknown review status 'rejected'"), std::string::npos) << out;
}

// ---------------------------------------------------------------------------------------------
// Read-only use

TEST(ReviewIntegrity, ReadOnlyDatabaseInAReadOnlyFolderCanBeRead) {
  // Root ignores file modes, so the commands run as nobody when this test runs as root.
  std::string as_user;
  if (::geteuid() == 0) {
    if (::access("/usr/bin/setpriv", X_OK) != 0)
      GTEST_SKIP() << "running as root without setpriv: a read-only file cannot be made read-only for root";
    as_user = "/usr/bin/setpriv --reuid=65534 --regid=65534 --clear-groups ";
  }
  const fs::path src = fresh_db("readonly");
  std::string frame;
  {
    WorkDb w(src);
    auto& c = w.conn();
    frame = items(c, "L2").at(0).sample_id;
    for (const char* n : {"alice", "bob"}) register_reviewer(c, n);
    record_decision(c, mark(first_item(c, "L2"), "alice", Verdict::Pass));
    draw_audit_sample(c, whole_pool(1));
    for (const char* n : {"alice", "bob"}) {
      DecisionInput d = mark(first_item(c, "L3"), n, Verdict::Pass);
      d.audit = true;
      record_decision(c, d);
    }
  }
  const fs::path dir = testing::temp_dir("integrity-ro-db");
  const fs::path p = dir / "work.db";
  fs::copy_file(src, p);
  const fs::path out = testing::temp_dir("integrity-ro-out");
  ASSERT_EQ(::chmod(out.c_str(), 0777), 0);
  ASSERT_EQ(::chmod(p.c_str(), 0444), 0);
  ASSERT_EQ(::chmod(dir.c_str(), 0555), 0);
  struct Restore {
    fs::path dir, p;
    ~Restore() {
      ::chmod(dir.c_str(), 0755);
      ::chmod(p.c_str(), 0644);
    }
  } restore{dir, p};
  const std::string db = " --work " + q(p);
  int rc = 0;
  std::string o = run("review status --json" + db, &rc, as_user);
  EXPECT_EQ(rc, 0) << o;
  EXPECT_EQ(json::parse(o)["decisions_by_reviewer"]["alice"]["pass"], 1) << o;
  o = run("stats --json" + db, &rc, as_user);
  EXPECT_EQ(rc, 0) << o;
  o = run("review export-decisions --out -" + db, &rc, as_user);
  EXPECT_EQ(rc, 0) << o;
  EXPECT_NE(o.find("\"reviewer\":\"alice\""), std::string::npos) << o;
  o = run("export --include-pending --out " + q(out / "release") + db, &rc, as_user);
  EXPECT_EQ(rc, 0) << o;
  EXPECT_TRUE(fs::exists(out / "release" / "manifest.json"));
  o = run("audit report --bootstrap-b 20 --out " + q(out / "audit") + db, &rc, as_user);
  EXPECT_EQ(rc, 0) << o;
  o = run("review sheets --layer L2 --sample " + frame + " --out " + q(out / "sheets") + db, &rc, as_user);
  EXPECT_EQ(rc, 0) << o;
  // A command that writes fails, naming the database file.
  o = run("review mark x.L2 --reviewer alice --pass" + db, &rc, as_user);
  EXPECT_NE(rc, 0);
  EXPECT_NE(o.find(p.string()), std::string::npos) << o;
  // Nothing was created beside it (no -wal, no -shm).
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

}  // namespace
}  // namespace covlm::db
