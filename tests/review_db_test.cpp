// The review's decisions: validation, derived status, corrections and regeneration, imports,
// concurrent writer processes, a process killed mid-burst, checkout and merge; the review CLI.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "builder/build.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "tests/fixtures.h"

namespace covlm::db {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

fs::path drafted_db(const std::string& name) {
  static fs::path built;
  if (built.empty()) {
    synth::SynthOptions o;
    o.seed = 5;
    o.sequences = 2;
    o.frames = 40;
    o.images = synth::ImageMode::None;
    BuildOptions b;
    b.spd_root = testing::generated_tree("review", o) / "V2X-Seq-SPD";
    b.work_db = testing::temp_dir("review-built") / "work.db";
    b.stages = {"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"};
    b.drafts.drafter = "offline";
    b.log = nullptr;
    run_build(b);
    built = b.work_db;
  }
  const fs::path out = testing::temp_dir("review-" + name) / "work.db";
  {
    WorkDb w(built);
    Statement s(w.conn(), "VACUUM INTO ?");
    s.bind(1, out.string()).run();
  }
  return out;
}

std::string first_item(WorkDb& w, const std::string& layer) { return items(w.conn(), layer).at(0).item_id; }

int64_t decision_count(WorkDb& w) {
  Statement s(w.conn(), "SELECT COUNT(*) FROM decisions");
  s.step();
  return s.int64(0);
}

DecisionInput mark(const std::string& item, const std::string& reviewer, Verdict v,
                   std::vector<std::string> cats = {}) {
  DecisionInput d;
  d.item_id = item;
  d.reviewer = reviewer;
  d.verdict = v;
  d.categories = std::move(cats);
  d.new_reviewer = true;
  return d;
}

TEST(Review, StatusFollowsDecisionsCorrectionsAndRegeneration) {
  WorkDb w(drafted_db("status"));
  const std::string item = first_item(w, "L3");
  EXPECT_EQ(item_status(w.conn(), item)->status, "pending");
  record_decision(w.conn(), mark(item, "alice", Verdict::Reject, {"2", "image_grounding"}));
  const auto st = item_status(w.conn(), item);
  EXPECT_EQ(st->status, "reject");
  const auto ds = decisions(w.conn(), item);
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].categories, (std::vector<std::string>{"critical_objects", "image_grounding"}));
  EXPECT_EQ(ds[0].round, 1);
  // A correction is a new version: pending again, then passed.
  const auto cur = current_version(w.conn(), item);
  json fixed = json::parse(cur->content_json);
  fixed["reason"] = "Corrected by the reviewer.";
  EXPECT_EQ(add_correction(w.conn(), item, "alice", fixed.dump(), "reason was wrong"), 2);
  EXPECT_EQ(item_status(w.conn(), item)->status, "pending");
  EXPECT_EQ(current_version(w.conn(), item)->draft_status, "unchecked");
  replace_checks(w.conn(), current_version(w.conn(), item)->version_id, {}, "passed");  // as the checks would
  record_decision(w.conn(), mark(item, "bob", Verdict::Pass));
  EXPECT_EQ(item_status(w.conn(), item)->status, "pass");
  EXPECT_EQ(decisions(w.conn(), item).back().round, 2);
  // Any reviewer's reject of the current version holds the item back.
  record_decision(w.conn(), mark(item, "carol", Verdict::Reject, {"other"}));
  EXPECT_EQ(item_status(w.conn(), item)->status, "reject");
  request_regeneration(w.conn(), item, "carol", "try again");
  EXPECT_EQ(item_status(w.conn(), item)->status, "regenerating");
  // The filters.
  StatusFilter f;
  f.status = "regenerating";
  EXPECT_EQ(item_statuses(w.conn(), f).size(), 1u);
  // A reviewer's queue: items whose current version they have not judged. Alice judged version 1
  // only, so the corrected item is back in her queue; Bob judged version 2.
  const size_t all = item_statuses(w.conn(), {}).size();
  f = {};
  f.reviewer_pending = "alice";
  EXPECT_EQ(item_statuses(w.conn(), f).size(), all);
  f.reviewer_pending = "bob";
  EXPECT_EQ(item_statuses(w.conn(), f).size(), all - 1);
}

TEST(Review, BadDecisionsAreRefusedAndWriteNothing) {
  WorkDb w(drafted_db("bad"));
  const std::string item = first_item(w, "L2");
  auto expect_error = [&](const DecisionInput& d, const std::string& words) {
    try {
      record_decision(w.conn(), d);
      ADD_FAILURE() << "no error for " << d.item_id;
    } catch (const ReviewError& e) {
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  expect_error(mark("val_999999.L2", "alice", Verdict::Pass), "unknown item 'val_999999.L2'");
  expect_error(mark(item, "alice", Verdict::Reject, {"7"}), "unknown issue category '7'");
  expect_error(mark(item, "alice", Verdict::Reject), "needs at least one issue category");
  expect_error(mark(item, "alice", Verdict::Pass, {"1"}), "cannot carry issue categories");
  expect_error(mark(item, "no spaces please", Verdict::Pass), "reviewer name");
  // A batch with one bad decision writes none of them.
  EXPECT_THROW(record_decisions(w.conn(), {mark(item, "alice", Verdict::Pass), mark("nope", "alice", Verdict::Pass)}),
               ReviewError);
  EXPECT_EQ(decision_count(w), 0);
  EXPECT_EQ(issue_categories(w.conn()).size(), 6u);
}

// Forked writers, each with its own connection, as separate reviewer processes would be.
TEST(Review, FourConcurrentWriterProcessesLoseNothing) {
  const fs::path p = drafted_db("concurrent");
  std::vector<std::string> ids;
  {
    WorkDb w(p);
    for (const auto& it : items(w.conn())) ids.push_back(it.item_id);
  }
  std::vector<pid_t> kids;
  for (int k = 0; k < 4; ++k) {
    const pid_t pid = fork();
    if (pid == 0) {
      int rc = 0;
      try {
        WorkDb w(p);
        for (int i = 0; i < 500; ++i)
          record_decision(w.conn(), mark(ids[static_cast<size_t>(i) % ids.size()], "r" + std::to_string(k),
                                         i % 3 ? Verdict::Pass : Verdict::Reject, i % 3 ? std::vector<std::string>{}
                                                                                         : std::vector<std::string>{"3"}));
      } catch (const std::exception& e) {
        std::fprintf(stderr, "writer %d: %s\n", k, e.what());
        rc = 1;
      }
      _exit(rc);
    }
    kids.push_back(pid);
  }
  for (pid_t pid : kids) {
    int st = 0;
    waitpid(pid, &st, 0);
    EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0);
  }
  WorkDb w(p);
  EXPECT_EQ(decision_count(w), 2000);
}

TEST(Review, KilledDuringABurstKeepsEveryAcknowledgedDecision) {
  const fs::path p = drafted_db("kill");
  std::vector<std::string> ids;
  {
    WorkDb w(p);
    for (const auto& it : items(w.conn())) ids.push_back(it.item_id);
  }
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  const pid_t pid = fork();
  if (pid == 0) {
    close(pipefd[0]);
    WorkDb w(p);
    for (int i = 0;; ++i) {
      record_decision(w.conn(), mark(ids[static_cast<size_t>(i) % ids.size()], "burst", Verdict::Pass));
      const char ack = 'a';  // acknowledged: record_decision returned
      if (write(pipefd[1], &ack, 1) != 1) _exit(1);
    }
  }
  close(pipefd[1]);
  int acked = 0;
  char buf[64];
  while (acked < 150) {
    const ssize_t n = read(pipefd[0], buf, sizeof buf);
    if (n <= 0) break;
    acked += static_cast<int>(n);
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  while (true) {  // acknowledgements written before the kill
    const ssize_t n = read(pipefd[0], buf, sizeof buf);
    if (n <= 0) break;
    acked += static_cast<int>(n);
  }
  close(pipefd[0]);
  WorkDb w(p);
  EXPECT_GE(decision_count(w), acked);
  EXPECT_LE(decision_count(w), acked + 1);
}

TEST(Review, CheckoutAndMergeAppendAndReportConflicts) {
  const fs::path main_db = drafted_db("merge");
  const fs::path copy = main_db.parent_path() / "copy.db";
  std::string a, b;
  {
    WorkDb w(main_db);
    const auto its = items(w.conn(), "L3");
    a = its[0].item_id;
    b = its[1].item_id;
    Statement s(w.conn(), "VACUUM INTO ?");
    s.bind(1, copy.string()).run();
  }
  {
    WorkDb c(copy);
    record_decision(c.conn(), mark(a, "dana", Verdict::Pass));
    record_decision(c.conn(), mark(b, "dana", Verdict::Reject, {"4"}));
  }
  WorkDb w(main_db);
  record_decision(w.conn(), mark(b, "dana", Verdict::Pass));  // dana changed her mind elsewhere
  const MergeReport r = merge_decisions(w.conn(), copy.string());
  EXPECT_EQ(r.appended, 2);
  ASSERT_EQ(r.conflicts.size(), 1u);
  EXPECT_NE(r.conflicts[0].find(b), std::string::npos);
  EXPECT_EQ(decision_count(w), 3);  // nothing overwritten: both of dana's verdicts on b stay
  const MergeReport again = merge_decisions(w.conn(), copy.string());
  EXPECT_EQ(again.appended, 0);
  EXPECT_EQ(again.already_present, 2);
}

std::string run(const std::string& args, int* rc) { return testing::run_covlm(args, rc); }

TEST(ReviewCli, MarkImportStatusExportAndRegenerate) {
  const fs::path p = drafted_db("cli");
  std::string l2, l3;
  {
    WorkDb w(p);
    l2 = first_item(w, "L2");
    l3 = first_item(w, "L3");
  }
  const std::string db = " --work '" + p.string() + "'";
  int rc = 0;
  std::string out = run("review register alice bob carol" + db, &rc);
  EXPECT_EQ(rc, 0) << out;
  out = run("review mark " + l2 + db + " --reviewer alice --reject", &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("needs at least one issue category"), std::string::npos) << out;
  out = run("review mark nope.L2" + db + " --reviewer alice --pass", &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("unknown item 'nope.L2'"), std::string::npos) << out;
  out = run("review mark " + l2 + db + " --reviewer alice --reject --category 1 --category 5 --note 'sky is wrong'", &rc);
  EXPECT_EQ(rc, 0) << out;

  const fs::path jsonl = p.parent_path() / "d.jsonl", csv = p.parent_path() / "d.csv", bad = p.parent_path() / "bad.jsonl";
  std::ofstream(jsonl) << json{{"item_id", l3}, {"reviewer", "bob"}, {"verdict", "pass"}}.dump() << "\n";
  std::ofstream(csv) << "item_id,reviewer,verdict,categories,note\n" << l3 << ",carol,reject,\"2;3\",\"a, b\"\n";
  std::ofstream(bad) << json{{"item_id", l3}, {"verdict", "pass"}}.dump() << "\n"
                     << json{{"item_id", l3}, {"reviewer", "x"}, {"verdict", "maybe"}}.dump() << "\n";
  EXPECT_EQ((run("review import '" + jsonl.string() + "'" + db, &rc), rc), 0);
  EXPECT_EQ((run("review import '" + csv.string() + "'" + db, &rc), rc), 0);
  out = run("review import '" + bad.string() + "'" + db, &rc);
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("bad.jsonl:1: field 'reviewer'"), std::string::npos) << out;
  {
    WorkDb w(p);
    EXPECT_EQ(decision_count(w), 3);
    const auto d = decisions(w.conn(), l3);
    EXPECT_EQ(d.back().note, "a, b");
    EXPECT_EQ(d.back().categories, (std::vector<std::string>{"critical_objects", "decision_reasoning"}));
  }
  out = run("review status --json" + db, &rc);
  ASSERT_EQ(rc, 0) << out;
  const json st = json::parse(out);
  EXPECT_EQ(st["by_layer_and_status"]["L2"]["reject"], 1);
  EXPECT_EQ(st["decisions_by_reviewer"]["carol"]["reject"], 1);
  EXPECT_EQ(st["reject_categories"]["image_grounding"], 1);

  const fs::path dec = p.parent_path() / "decisions.jsonl";
  EXPECT_EQ((run("review export-decisions --out '" + dec.string() + "'" + db, &rc), rc), 0);
  std::ifstream in(dec);
  int lines = 0;
  for (std::string line; std::getline(in, line);) ++lines;
  EXPECT_EQ(lines, 3);

  out = run("review regenerate --drafter offline" + db, &rc);
  EXPECT_NE(rc, 0);  // who asks is recorded: --reviewer is required
  out = run("review regenerate --drafter offline --reviewer carol" + db, &rc);
  EXPECT_EQ(rc, 0) << out;
  WorkDb w(p);
  const auto v2 = current_version(w.conn(), l2);
  EXPECT_EQ(v2->version_no, 2);
  EXPECT_EQ(v2->origin, "regenerated");
  // The offline drafter writes the same text again, and a reject of that text still holds.
  ASSERT_EQ(v2->content_json, item_version(w.conn(), l2, 1)->content_json);
  EXPECT_EQ(item_status(w.conn(), l2)->status, "reject");
  EXPECT_EQ(item_status(w.conn(), l3)->version_no, 2);  // carol's reject of l3 regenerated too
  EXPECT_TRUE(open_regeneration_requests(w.conn()).empty());
}

}  // namespace
}  // namespace covlm::db
