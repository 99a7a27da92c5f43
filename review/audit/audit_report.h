// `covlm audit report`: from a stored audit sample and two reviewers' audit decisions,
// the first-pass error rate with Wilson intervals, two-reviewer agreement, agreement per issue
// category and the disagreements awaiting adjudication; as Markdown, JSON and PNG figures.
//
// Each reviewer's verdict on a sampled item is their latest audit decision on version 1. The
// items both reviewers judged are the analysis set. An item "did not pass on first inspection"
// when its final label is reject: the common verdict where the reviewers agree, the adjudicated
// label where they do not. While a disagreement is unadjudicated the error rates it touches are
// undefined, with the range they could still take.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "db/audit_db.h"
#include "db/sqlite.h"
#include "review/audit/audit_stats.h"

namespace covlm::audit {

struct AuditReportOptions {
  std::int64_t sample_id = 0;          // 0: the first sample drawn
  std::vector<std::string> reviewers;  // R1, R2; empty: the two with audit decisions on the sample
  std::uint64_t bootstrap_seed = 1;
  int bootstrap_B = 2000;
};

struct StratumErrorRate {
  std::string stratum;              // "overall" for the whole sample
  std::int64_t population = 0;      // N, or N_h
  std::int64_t sampled = 0;         // n, or k_h
  std::int64_t judged_by_both = 0;  // the trials of the estimate
  std::int64_t rejects = 0;         // final label reject (agreed or adjudicated)
  std::int64_t pending = 0;         // disagreements not yet adjudicated
  ProportionEstimate estimate;      // rejects / judged_by_both; undefined while pending > 0
};

struct ReviewerRejectRate {
  std::string reviewer;
  ProportionEstimate estimate;  // over the analysis set, so it matches the 2x2 margins
};

struct CategoryRow {
  std::string label;  // as the paper names it
  CategoryAgreement agreement;
};

struct Disagreement {
  std::string item_id, stratum;
  db::AuditJudgement r1, r2;
  std::optional<db::Adjudication> adjudication;
};

struct AuditReport {
  db::AuditSample sample;
  std::string r1, r2;
  // Coverage of the sample.
  std::int64_t judged_by_both = 0;
  std::vector<std::string> only_r1, only_r2, judged_by_none;  // item ids, by sample position
  std::int64_t other_version_decisions = 0;  // audit decisions on later versions, not counted
  // The first-pass error rate.
  StratumErrorRate overall;
  std::vector<StratumErrorRate> strata;  // every stratum of the sample, ascending
  std::vector<ReviewerRejectRate> reviewer_rates;  // R1, R2
  // Pass/reject agreement over the analysis set.
  AgreementStats agreement;
  BootstrapInterval kappa_bootstrap;
  std::vector<CategoryRow> categories;  // the six issue categories first
  std::vector<Disagreement> disagreements;  // by sample position
  std::int64_t adjudicated = 0, pending = 0;
};

// Throws db::AuditError when there is no such sample, when the reviewers are not exactly two,
// or when bootstrap_B < 1.
AuditReport build_audit_report(db::Connection& c, const AuditReportOptions& options = {});

// Statistics with three decimals; undefined ones as "undefined (reason)".
std::string format_markdown(const AuditReport& report);
// Statistics rounded to six decimals so the file is identical whenever the report is rebuilt;
// an undefined statistic is {"value": null, "undefined": "reason"}.
nlohmann::ordered_json to_json(const AuditReport& report);

// Writes report.md (format "md"), report.json ("json") or both ("both") into out_dir (created
// if needed), and the figures agreement_table.png, category_agreement.png and error_rate.png.
// Throws std::invalid_argument on another format, std::runtime_error when a file cannot be
// written.
void write_audit_report(const AuditReport& report, const std::filesystem::path& out_dir,
                        const std::string& format = "both");

// "0.175", "undefined (no items)".
std::string format_statistic(const Statistic& s);
// "[0.087, 0.320]", "undefined (no items)".
std::string format_interval(const Interval& i);

}  // namespace covlm::audit
