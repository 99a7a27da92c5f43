// The two-reviewer audit workflow on a built work database: the stored sample, blind
// audit decisions kept apart from the main review, adjudication, and the report with figures.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "builder/build.h"
#include "builder/util/sha256.h"
#include "db/audit_db.h"
#include "db/drafts_db.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/audit/audit_figures.h"
#include "review/audit/audit_report.h"
#include "review/audit/audit_sample.h"
#include "review/audit/audit_stats.h"
#include "tests/fixtures.h"

namespace covlm {
namespace {
namespace fs = std::filesystem;
using db::Verdict;

synth::SynthOptions audit_tree() {
  synth::SynthOptions o;
  o.seed = 11;
  o.sequences = 2;
  o.frames = 40;
  o.width = 320;
  o.height = 192;
  o.images = synth::ImageMode::None;
  return o;
}

// A work database with offline drafts of every layer, built once and copied fresh per test.
fs::path drafted_db(const std::string& name) {
  static fs::path built;
  if (built.empty()) {
    built = testing::temp_dir("audit-built") / "work.db";
    BuildOptions b;
    b.spd_root = testing::generated_tree("audit", audit_tree()) / "V2X-Seq-SPD";
    b.work_db = built;
    b.stages = {"keyframes", "evidence", "planning", "cdqa", "drafts", "checks"};
    b.drafts.drafter = "offline";
    b.log = nullptr;
    run_build(b);
  }
  const fs::path out = testing::temp_dir("audit-" + name) / "work.db";
  fs::copy_file(built, out);
  return out;
}

int64_t count(db::Connection& c, const std::string& sql) {
  db::Statement s(c, sql);
  s.step();
  return s.int64(0);
}

db::AuditSampleOptions sample_options(int64_t n, uint64_t seed) {
  db::AuditSampleOptions o;
  o.n = n;
  o.seed = seed;
  return o;
}

db::DecisionInput audit_decision(const std::string& item, const std::string& reviewer, Verdict v,
                                 std::vector<std::string> categories = {}) {
  db::DecisionInput d;
  d.item_id = item;
  d.reviewer = reviewer;
  d.verdict = v;
  d.categories = std::move(categories);
  d.audit = true;
  d.version_no = 1;
  d.new_reviewer = true;
  return d;
}

std::string slurp(const fs::path& p) { return read_file_bytes(p); }

bool has_nan_or_inf(const std::string& text) {
  static const std::regex bad(R"(\b(nan|inf|infinity)\b)", std::regex::icase);
  return std::regex_search(text, bad);
}

void expect_png(const fs::path& p, int min_width, int min_height) {
  SCOPED_TRACE(p.string());
  ASSERT_TRUE(fs::exists(p));
  ASSERT_GT(fs::file_size(p), 0u);
  const std::string bytes = slurp(p);
  ASSERT_GE(bytes.size(), 8u);
  EXPECT_EQ(bytes.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  const cv::Mat img = cv::imread(p.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_GE(img.cols, min_width);
  EXPECT_GE(img.rows, min_height);
}

TEST(AuditWorkflow, SampleIsReproducibleAndStoredOnce) {
  db::WorkDb w(drafted_db("sample"));
  auto& c = w.conn();

  std::vector<std::string> pool_ids;
  for (const auto& layer : {"L3", "L4"})
    for (const auto& v : db::current_versions(c, layer)) pool_ids.push_back(v.item_id);
  ASSERT_GE(pool_ids.size(), 40u);

  const db::AuditSample s = db::draw_audit_sample(c, sample_options(40, 2024));
  EXPECT_FALSE(s.already_drawn);
  EXPECT_EQ(s.sample_id, 1);
  EXPECT_EQ(s.seed, 2024u);
  ASSERT_EQ(s.items.size(), 40u);
  EXPECT_EQ(s.pool_size, static_cast<int64_t>(pool_ids.size()));
  EXPECT_EQ(s.pool_digest, audit::pool_digest(pool_ids));
  EXPECT_EQ(s.layers, (std::vector<std::string>{"L3", "L4"}));
  EXPECT_EQ(s.strata_spec, (std::vector<std::string>{"layer", "group"}));

  int64_t allocated = 0, sizes = 0;
  std::set<std::string> keys;
  for (const auto& h : s.strata) {
    allocated += h.allocated;
    sizes += h.size;
    keys.insert(h.stratum);
    EXPECT_LE(h.allocated, h.size);
  }
  EXPECT_EQ(allocated, 40);
  EXPECT_EQ(sizes, s.pool_size);
  EXPECT_TRUE(keys.contains("L4|rationale"));
  for (const auto& k : keys)
    EXPECT_TRUE(k == "L4|rationale" || k == "L3|prediction" || k == "L3|maneuver_qa" || k == "L3|v2x_evidence") << k;

  // Rank keys are the persisted hash ranks, ascending within each stratum.
  for (size_t i = 0; i < s.items.size(); ++i) {
    const auto& it = s.items[i];
    EXPECT_EQ(it.position, static_cast<int64_t>(i));
    EXPECT_EQ(it.rank_hex, audit::rank_key(2024, it.item_id).hex);
    if (i > 0 && s.items[i - 1].stratum == it.stratum) {
      EXPECT_LT(s.items[i - 1].rank_hex, it.rank_hex);
    }
    EXPECT_TRUE(db::is_in_audit_sample(c, it.item_id));
  }
  EXPECT_FALSE(db::is_in_audit_sample(c, db::current_versions(c, "L2").at(0).item_id));

  const int64_t item_rows = count(c, "SELECT COUNT(*) FROM audit_items");
  const int64_t strata_rows = count(c, "SELECT COUNT(*) FROM audit_strata");
  // The same seed and pool: the stored sample, not a copy; naming the layers in another order
  // is the same pool.
  db::AuditSampleOptions again = sample_options(40, 2024);
  again.layers = {"L4", "L3"};
  const db::AuditSample s2 = db::draw_audit_sample(c, again);
  EXPECT_TRUE(s2.already_drawn);
  EXPECT_EQ(s2.sample_id, s.sample_id);
  ASSERT_EQ(s2.items.size(), s.items.size());
  for (size_t i = 0; i < s.items.size(); ++i) EXPECT_EQ(s2.items[i].item_id, s.items[i].item_id);
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_samples"), 1);
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_items"), item_rows);
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_strata"), strata_rows);

  // Another seed: a new sample, which becomes the latest.
  const db::AuditSample s3 = db::draw_audit_sample(c, sample_options(40, 2025));
  EXPECT_FALSE(s3.already_drawn);
  EXPECT_EQ(s3.sample_id, 2);
  std::set<std::string> a, b;
  for (const auto& it : s.items) a.insert(it.item_id);
  for (const auto& it : s3.items) b.insert(it.item_id);
  EXPECT_NE(a, b);
  ASSERT_TRUE(db::latest_audit_sample(c));
  EXPECT_EQ(db::latest_audit_sample(c)->sample_id, 2);
  EXPECT_EQ(db::audit_samples(c).size(), 2u);
  EXPECT_TRUE(db::is_in_audit_sample(c, 1, s.items[0].item_id));

  // Another database with the same pool redraws the same items.
  db::WorkDb other(drafted_db("sample-other"));
  const db::AuditSample elsewhere = db::draw_audit_sample(other.conn(), sample_options(40, 2024));
  ASSERT_EQ(elsewhere.items.size(), s.items.size());
  for (size_t i = 0; i < s.items.size(); ++i) EXPECT_EQ(elsewhere.items[i].item_id, s.items[i].item_id);
  EXPECT_EQ(elsewhere.pool_digest, s.pool_digest);

  db::AuditSampleOptions bad = sample_options(40, 1);
  bad.strata = {"colour"};
  EXPECT_THROW(db::draw_audit_sample(c, bad), db::AuditError);
  bad = sample_options(40, 1);
  bad.layers = {"L5"};
  EXPECT_THROW(db::draw_audit_sample(c, bad), db::AuditError);
  EXPECT_THROW(db::draw_audit_sample(c, sample_options(0, 1)), db::AuditError);
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_samples"), 2);
}

TEST(AuditWorkflow, ReportOnScriptedDecisions) {
  db::WorkDb w(drafted_db("report"));
  auto& c = w.conn();
  const db::AuditSample s = db::draw_audit_sample(c, sample_options(40, 7));
  ASSERT_EQ(s.items.size(), 40u);
  // Scripted in a fixed scrambled order (7 is prime to 40) so the verdicts spread over the strata.
  std::vector<std::string> ids;
  for (size_t k = 0; k < s.items.size(); ++k) ids.push_back(s.items[k * 7 % s.items.size()].item_id);
  const auto before = db::item_statuses(c);

  // a = 30 both pass; b = 3 alice pass, bob reject; c = 2 alice reject, bob pass; d = 5 both reject.
  std::vector<db::DecisionInput> script;
  for (int i = 0; i < 30; ++i) {
    script.push_back(audit_decision(ids[i], "alice", Verdict::Pass));
    script.push_back(audit_decision(ids[i], "bob", Verdict::Pass));
  }
  for (int i = 30; i < 33; ++i) {
    script.push_back(audit_decision(ids[i], "alice", Verdict::Pass));
    script.push_back(audit_decision(ids[i], "bob", Verdict::Reject, {"critical_objects"}));
  }
  for (int i = 33; i < 35; ++i) {
    script.push_back(audit_decision(ids[i], "alice", Verdict::Reject, {"action"}));
    script.push_back(audit_decision(ids[i], "bob", Verdict::Pass));
  }
  for (int i = 35; i < 40; ++i) {
    script.push_back(audit_decision(ids[i], "alice", Verdict::Reject,
                                    i == 35 ? std::vector<std::string>{"3", "action"} : std::vector<std::string>{"3"}));
    script.push_back(audit_decision(ids[i], "bob", Verdict::Reject, {"decision_reasoning"}));
  }
  db::record_decisions(c, script);
  // One blind verdict per auditor and item: a second one is refused, so the report cannot follow
  // whatever an auditor decided last.
  EXPECT_THROW(db::record_decision(c, audit_decision(ids[0], "alice", Verdict::Reject, {"other"})), db::ReviewError);
  // A main-review decision on a sampled item stays out of the audit.
  db::DecisionInput main_review;
  main_review.item_id = ids[1];
  main_review.reviewer = "carol";
  main_review.verdict = Verdict::Reject;
  main_review.categories = {"other"};
  main_review.new_reviewer = true;
  db::record_decision(c, main_review);

  // The audit leaves the main review as it was (only carol's decision counts there).
  const auto after = db::item_statuses(c);
  ASSERT_EQ(after.size(), before.size());
  for (size_t i = 0; i < after.size(); ++i) {
    SCOPED_TRACE(after[i].item_id);
    if (after[i].item_id == ids[1]) {
      EXPECT_EQ(after[i].status, "reject");
      EXPECT_EQ(after[i].decisions, 1);
      continue;
    }
    EXPECT_EQ(after[i].status, before[i].status);
    EXPECT_EQ(after[i].decisions, before[i].decisions);
  }

  audit::AuditReportOptions ro;
  ro.bootstrap_seed = 99;
  ro.bootstrap_B = 500;
  const audit::AuditReport pending = audit::build_audit_report(c, ro);
  EXPECT_EQ(pending.r1, "alice");
  EXPECT_EQ(pending.r2, "bob");
  EXPECT_EQ(pending.judged_by_both, 40);
  EXPECT_EQ(pending.disagreements.size(), 5u);
  EXPECT_EQ(pending.pending, 5);
  EXPECT_FALSE(pending.overall.estimate.proportion.defined);
  EXPECT_EQ(pending.overall.estimate.proportion.undefined_reason, "5 of 5 disagreements not yet adjudicated");
  EXPECT_NE(audit::format_markdown(pending).find("undefined (5 of 5 disagreements not yet adjudicated); between "
                                                 "0.125 and 0.250"),
            std::string::npos);

  db::register_reviewer(c, "dana");
  // Only disagreements are adjudicated, and only items of the sample.
  const auto raw_before = db::decisions(c, "", true);
  EXPECT_THROW(db::adjudicate(c, 0, ids[0], Verdict::Pass, {}, "", "dana"), db::AuditError);
  EXPECT_THROW(db::adjudicate(c, 0, ids[36], Verdict::Reject, {"3"}, "", "dana"), db::AuditError);
  EXPECT_THROW(db::adjudicate(c, 0, db::current_versions(c, "L2").at(0).item_id, Verdict::Pass, {}, "", "dana"),
               db::AuditError);
  EXPECT_THROW(db::adjudicate(c, 0, ids[30], Verdict::Reject, {}, "", "dana"), db::ReviewError);  // no category
  for (int i = 30; i < 33; ++i)
    db::adjudicate(c, s.sample_id, ids[i], Verdict::Reject, {"critical_objects"}, "the roadside object is wrong",
                   "dana");
  db::adjudicate(c, s.sample_id, ids[33], Verdict::Reject, {"action"}, "first thought", "dana");
  db::adjudicate(c, s.sample_id, ids[33], Verdict::Pass, {}, "on reflection fine", "dana");  // supersedes
  db::adjudicate(c, s.sample_id, ids[34], Verdict::Pass, {}, "", "dana");
  // The raw decisions are untouched.
  const auto raw_after = db::decisions(c, "", true);
  ASSERT_EQ(raw_after.size(), raw_before.size());
  for (size_t i = 0; i < raw_after.size(); ++i) {
    EXPECT_EQ(raw_after[i].uid, raw_before[i].uid);
    EXPECT_EQ(raw_after[i].verdict, raw_before[i].verdict);
  }
  EXPECT_EQ(db::adjudications(c, s.sample_id).size(), 5u);
  EXPECT_EQ(db::adjudications(c, s.sample_id).at(ids[33]).verdict, "pass");

  const audit::AuditReport r = audit::build_audit_report(c, ro);
  const auto& t = r.agreement.table;
  EXPECT_EQ(t.a, 30);
  EXPECT_EQ(t.b, 3);
  EXPECT_EQ(t.c, 2);
  EXPECT_EQ(t.d, 5);
  const audit::AgreementStats expect = audit::agreement({30, 3, 2, 5});
  EXPECT_DOUBLE_EQ(r.agreement.observed.value, 0.875);
  ASSERT_TRUE(r.agreement.kappa.defined);
  EXPECT_DOUBLE_EQ(r.agreement.kappa.value, expect.kappa.value);
  EXPECT_DOUBLE_EQ(r.agreement.kappa_se.value, expect.kappa_se.value);
  EXPECT_DOUBLE_EQ(r.agreement.mcnemar.p_value.value, 1.0);  // b = 3, c = 2
  const audit::BootstrapInterval boot = audit::bootstrap_kappa({30, 3, 2, 5}, 99, 500);
  EXPECT_DOUBLE_EQ(r.kappa_bootstrap.percentile95.lower, boot.percentile95.lower);
  EXPECT_DOUBLE_EQ(r.kappa_bootstrap.percentile95.upper, boot.percentile95.upper);

  // Error rate: 5 agreed rejects + 3 adjudicated rejects of 40.
  EXPECT_EQ(r.pending, 0);
  EXPECT_EQ(r.adjudicated, 5);
  const auto& e = r.overall.estimate;
  EXPECT_EQ(e.successes, 8);
  EXPECT_EQ(e.trials, 40);
  EXPECT_EQ(e.population, s.pool_size);
  const audit::ProportionEstimate want = audit::wilson_interval(8, 40, s.pool_size);
  ASSERT_TRUE(e.proportion.defined && e.wilson95.defined);
  EXPECT_DOUBLE_EQ(e.proportion.value, 0.2);
  EXPECT_DOUBLE_EQ(e.wilson95.lower, want.wilson95.lower);
  EXPECT_DOUBLE_EQ(e.wilson95.upper, want.wilson95.upper);
  EXPECT_EQ(e.fpc_applied, 40.0 / static_cast<double>(s.pool_size) >= audit::kFpcMinShare);
  int64_t sampled = 0, judged = 0, rejects = 0, population = 0;
  for (const auto& h : r.strata) {
    sampled += h.sampled;
    judged += h.judged_by_both;
    rejects += h.rejects;
    population += h.population;
  }
  EXPECT_EQ(sampled, 40);
  EXPECT_EQ(judged, 40);
  EXPECT_EQ(rejects, 8);
  EXPECT_EQ(population, s.pool_size);
  ASSERT_EQ(r.reviewer_rates.size(), 2u);
  EXPECT_EQ(r.reviewer_rates[0].estimate.successes, 7);
  EXPECT_EQ(r.reviewer_rates[1].estimate.successes, 8);

  // Categories: alice's reject of the first item was superseded by her pass, so "other" is unflagged.
  std::map<std::string, audit::CategoryAgreement> cats;
  for (const auto& row : r.categories) cats[row.agreement.category] = row.agreement;
  ASSERT_EQ(r.categories.size(), 6u);
  EXPECT_EQ(r.categories[1].label, "Critical objects and V2X evidence");
  EXPECT_EQ(cats["other"].r1_flagged, 0);
  EXPECT_EQ(cats["decision_reasoning"].r1_flagged, 5);
  EXPECT_EQ(cats["decision_reasoning"].r2_flagged, 5);
  EXPECT_EQ(cats["decision_reasoning"].both_flagged, 5);
  ASSERT_TRUE(cats["decision_reasoning"].kappa.defined);
  EXPECT_DOUBLE_EQ(cats["decision_reasoning"].kappa.value, 1.0);
  EXPECT_EQ(cats["action"].r1_flagged, 3);
  EXPECT_EQ(cats["action"].kappa.undefined_reason, "too rare for kappa");
  EXPECT_EQ(cats["critical_objects"].r2_flagged, 3);
  EXPECT_DOUBLE_EQ(cats["critical_objects"].positive_agreement.value, 0.0);

  ASSERT_EQ(r.disagreements.size(), 5u);
  std::map<std::string, const audit::Disagreement*> dis;
  for (size_t i = 0; i < r.disagreements.size(); ++i) {
    dis[r.disagreements[i].item_id] = &r.disagreements[i];
    if (i > 0) {  // listed in sample order
      const auto pos = [&](const std::string& id) {
        return std::find_if(s.items.begin(), s.items.end(), [&](const auto& it) { return it.item_id == id; })->position;
      };
      EXPECT_LT(pos(r.disagreements[i - 1].item_id), pos(r.disagreements[i].item_id));
    }
  }
  ASSERT_TRUE(dis.contains(ids[30]) && dis.contains(ids[33]));
  EXPECT_EQ(dis[ids[30]]->r1.verdict, "pass");
  EXPECT_EQ(dis[ids[30]]->r2.verdict, "reject");
  EXPECT_EQ(dis[ids[30]]->r2.categories, std::vector<std::string>{"critical_objects"});
  ASSERT_TRUE(dis[ids[33]]->adjudication);
  EXPECT_EQ(dis[ids[33]]->adjudication->verdict, "pass");
  EXPECT_EQ(dis[ids[33]]->adjudication->note, "on reflection fine");

  // Written twice from two builds: the same bytes.
  const fs::path out1 = testing::temp_dir("audit-report-1"), out2 = testing::temp_dir("audit-report-2");
  audit::write_audit_report(r, out1, "both");
  audit::write_audit_report(audit::build_audit_report(c, ro), out2, "both");
  for (const char* f : {"report.json", "report.md", audit::kAgreementTablePng, audit::kCategoryAgreementPng,
                        audit::kErrorRatePng}) {
    SCOPED_TRACE(f);
    EXPECT_EQ(slurp(out1 / f), slurp(out2 / f));
  }
  expect_png(out1 / audit::kAgreementTablePng, 400, 300);
  expect_png(out1 / audit::kCategoryAgreementPng, 400, 300);
  expect_png(out1 / audit::kErrorRatePng, 400, 150);

  const std::string md = slurp(out1 / "report.md"), js = slurp(out1 / "report.json");
  EXPECT_FALSE(has_nan_or_inf(md));
  EXPECT_FALSE(has_nan_or_inf(js));
  for (const char* f : {audit::kAgreementTablePng, audit::kCategoryAgreementPng, audit::kErrorRatePng})
    EXPECT_NE(md.find(std::string("](") + f + ")"), std::string::npos) << f;
  EXPECT_NE(md.find("| **overall** | 8 | 40 | 0.200 |"), std::string::npos);
  EXPECT_NE(md.find("| observed agreement p_o | 0.875 |"), std::string::npos);
  EXPECT_NE(md.find("too rare for kappa"), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(js);
  EXPECT_EQ(j["agreement"]["table"]["b"], 3);
  EXPECT_DOUBLE_EQ(j["agreement"]["observed"]["value"].get<double>(), 0.875);
  EXPECT_EQ(j["error_rate"]["overall"]["estimate"]["x"], 8);
  EXPECT_EQ(j["sample"]["pool_digest"], s.pool_digest);
  EXPECT_EQ(j["disagreements"].size(), 5u);
  EXPECT_EQ(j["adjudicated"], 5);
}

TEST(AuditWorkflow, PartialJudgingAndUndefinedStatistics) {
  db::WorkDb w(drafted_db("partial"));
  auto& c = w.conn();
  const db::AuditSample s = db::draw_audit_sample(c, sample_options(10, 5));
  ASSERT_EQ(s.items.size(), 10u);
  std::vector<std::string> ids;
  for (const auto& it : s.items) ids.push_back(it.item_id);

  std::vector<db::DecisionInput> script;
  for (int i = 0; i <= 5; ++i) script.push_back(audit_decision(ids[i], "alice", Verdict::Pass));
  for (int i = 3; i <= 7; ++i) script.push_back(audit_decision(ids[i], "bob", Verdict::Pass));
  db::record_decisions(c, script);
  // An audit decision on a later version is refused: the audit judges first drafts only.
  db::register_reviewer(c, "erin");
  db::add_correction(c, ids[3], "erin", db::current_version(c, ids[3])->content_json, "tidied");
  db::DecisionInput later = audit_decision(ids[3], "alice", Verdict::Reject, {"other"});
  later.version_no = 2;
  EXPECT_THROW(db::record_decision(c, later), db::ReviewError);

  audit::AuditReportOptions ro;
  ro.bootstrap_B = 200;
  const audit::AuditReport r = audit::build_audit_report(c, ro);
  EXPECT_EQ(r.judged_by_both, 3);
  EXPECT_EQ(r.only_r1, (std::vector<std::string>{ids[0], ids[1], ids[2]}));
  EXPECT_EQ(r.only_r2, (std::vector<std::string>{ids[6], ids[7]}));
  EXPECT_EQ(r.judged_by_none, (std::vector<std::string>{ids[8], ids[9]}));
  EXPECT_EQ(r.other_version_decisions, 0);
  EXPECT_EQ(r.agreement.table.a, 3);
  EXPECT_FALSE(r.agreement.kappa.defined);
  EXPECT_FALSE(r.agreement.positive_agreement.defined);
  EXPECT_FALSE(r.kappa_bootstrap.percentile95.defined);
  ASSERT_TRUE(r.overall.estimate.proportion.defined);
  EXPECT_EQ(r.overall.estimate.successes, 0);
  // Strata nobody judged are undefined, not 0/0.
  bool some_empty = false;
  for (const auto& h : r.strata)
    if (h.judged_by_both == 0) {
      some_empty = true;
      EXPECT_FALSE(h.estimate.proportion.defined);
      EXPECT_EQ(h.estimate.proportion.undefined_reason,
                h.sampled == 0 ? "no items sampled in this stratum" : "no item judged by both reviewers yet");
    }
  EXPECT_TRUE(some_empty);

  const std::string md = audit::format_markdown(r);
  EXPECT_NE(md.find("| Cohen's kappa | undefined (chance agreement is 1"), std::string::npos);
  EXPECT_NE(md.find("## Not yet judged by both"), std::string::npos);
  EXPECT_FALSE(has_nan_or_inf(md));
  const std::string js = audit::to_json(r).dump(2);
  EXPECT_FALSE(has_nan_or_inf(js));
  EXPECT_TRUE(audit::to_json(r)["agreement"]["kappa"]["value"].is_null());

  db::register_reviewer(c, "dana");
  // Adjudication needs both verdicts.
  EXPECT_THROW(db::adjudicate(c, 0, ids[0], Verdict::Pass, {}, "", "dana"), db::AuditError);

  const fs::path out = testing::temp_dir("audit-partial");
  audit::write_audit_report(r, out, "md");
  EXPECT_TRUE(fs::exists(out / "report.md"));
  EXPECT_FALSE(fs::exists(out / "report.json"));
  expect_png(out / audit::kErrorRatePng, 400, 150);
  EXPECT_THROW(audit::write_audit_report(r, out, "xml"), std::invalid_argument);

  // A third auditor: the report must be told which two to compare.
  db::record_decision(c, audit_decision(ids[4], "carol", Verdict::Pass));
  EXPECT_THROW(audit::build_audit_report(c, ro), db::AuditError);
  ro.reviewers = {"bob", "carol"};
  const audit::AuditReport bc = audit::build_audit_report(c, ro);
  EXPECT_EQ(bc.r1, "bob");
  EXPECT_EQ(bc.judged_by_both, 1);
  ro.reviewers = {"bob"};
  EXPECT_THROW(audit::build_audit_report(c, ro), db::AuditError);
}

TEST(AuditWorkflow, NewDatabaseHasTheAuditTables) {
  db::WorkDb w(testing::temp_dir("audit-empty") / "work.db");
  auto& c = w.conn();
  EXPECT_FALSE(db::latest_audit_sample(c));
  EXPECT_FALSE(db::is_in_audit_sample(c, "val_000001.L4"));
  EXPECT_TRUE(db::audit_samples(c).empty());
  EXPECT_THROW(audit::build_audit_report(c), db::AuditError);
  EXPECT_THROW(db::draw_audit_sample(c, sample_options(10, 1)), db::AuditError);  // empty pool
  EXPECT_EQ(count(c, "SELECT COUNT(*) FROM audit_samples"), 0);
}

}  // namespace
}  // namespace covlm
