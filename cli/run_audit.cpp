// `covlm audit sample|adjudicate|report` (docs/audit.md). The audit's rules (version 1 only, the
// sample's items, no self-adjudication) live in db/ so every path obeys them.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <sstream>

#include "cli/commands.h"
#include "cli/dispatch.h"
#include "cli/options.h"
#include "cli/review_hooks.h"
#include "db/audit_db.h"
#include "db/review_db.h"
#include "db/work_db.h"
#include "review/audit/audit_report.h"

namespace covlm::cli {
namespace {

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');)
    if (!x.empty()) out.push_back(x);
  return out;
}

int Sample(int argc, char** argv) {
  CLI::App app{"Draw (or redraw) the reproducible audit sample: strata from stored columns, proportional "
               "largest-remainder allocation, hash-rank selection.",
               "covlm audit sample"};
  std::string work, strata = "layer,group", layers = "L3,L4";
  db::AuditSampleOptions o;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--n", o.n, "sample size")->capture_default_str()->check(Finite(1, 1e9));
  app.add_option("--seed", o.seed, "seed (the same seed and pool give the same sample anywhere)")->required();
  app.add_option("--strata", strata, "columns: layer, group, split, template")->capture_default_str();
  app.add_option("--layers", layers, "layers of the pool")->capture_default_str();
  bool list = false;
  app.add_flag("--list", list, "print the sampled item ids");
  CLI11_PARSE(app, argc, argv);
  o.strata = split_list(strata);
  o.layers = split_list(layers);
  db::WorkDb w(work);
  const db::AuditSample s = db::draw_audit_sample(w.conn(), o);
  const auto first = db::first_audit_sample(w.conn());
  std::printf("audit sample %lld%s: n = %lld of N = %lld (%s), seed %llu, pool digest %s\n",
              static_cast<long long>(s.sample_id), s.already_drawn ? " (already drawn: the same sample)" : "",
              static_cast<long long>(s.n), static_cast<long long>(s.pool_size), layers.c_str(),
              static_cast<unsigned long long>(s.seed), s.pool_digest.c_str());
  for (const auto& st : s.strata)
    std::printf("  %-24s N_h %6lld  n_h %4lld\n", st.stratum.c_str(), static_cast<long long>(st.size),
                static_cast<long long>(st.allocated));
  if (first && first->sample_id != s.sample_id)
    std::printf("note: commands without --sample (the audit window, review mark --audit, audit report, audit "
                "adjudicate) keep using sample %lld; pass --sample %lld for this one\n",
                static_cast<long long>(first->sample_id), static_cast<long long>(s.sample_id));
  if (list)
    for (const auto& it : s.items) std::printf("%s\t%s\t%s\n", it.item_id.c_str(), it.stratum.c_str(), it.rank_hex.c_str());
  return 0;
}

int Adjudicate(int argc, char** argv) {
  CLI::App app{"Record the final label of an item the two auditors disagree on (their decisions stay as they are).",
               "covlm audit adjudicate"};
  std::string work, verdict;
  db::AdjudicationInput in;
  app.add_option("item", in.item_id, "item id")->required();
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--verdict", verdict, "pass or reject")->required()->check(CLI::IsMember({"pass", "reject"}));
  app.add_option("--category", in.categories, "issue categories of a reject (repeatable)");
  app.add_option("--note", in.note, "why");
  app.add_option("--adjudicator", in.adjudicator, "your name")->required();
  app.add_option("--sample", in.sample_id, "audit sample id (default: the first drawn)");
  CLI11_PARSE(app, argc, argv);
  in.verdict = verdict == "pass" ? db::Verdict::Pass : db::Verdict::Reject;
  db::WorkDb w(work);
  const auto a = db::adjudicate(w.conn(), in);
  std::printf("%s: final label %s by %s\n", in.item_id.c_str(), verdict.c_str(), in.adjudicator.c_str());
  (void)a;
  return 0;
}

int Report(int argc, char** argv) {
  CLI::App app{"The audit report: first-pass error rate with Wilson intervals, agreement statistics, per-category "
               "agreement, disagreements, figures.",
               "covlm audit report"};
  std::string work, out, format = "both", reviewers;
  audit::AuditReportOptions o;
  app.add_option("--work", work, "work database")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "report folder")->required();
  app.add_option("--format", format, "md, json or both")->check(CLI::IsMember({"md", "json", "both"}))->capture_default_str();
  app.add_option("--sample", o.sample_id, "audit sample id (default: the first drawn)");
  app.add_option("--reviewers", reviewers, "the two auditors, R1,R2 (default: those who judged the sample)");
  app.add_option("--bootstrap-seed", o.bootstrap_seed, "seed of the kappa bootstrap")->capture_default_str();
  app.add_option("--bootstrap-b", o.bootstrap_B, "bootstrap replicates")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  o.reviewers = split_list(reviewers);
  db::WorkDb w(work, db::Connection::ReadOnly{});
  const audit::AuditReport r = audit::build_audit_report(w.conn(), o);
  audit::write_audit_report(r, out, format);
  std::printf("audit report on sample %lld (of %zu drawn) written to %s (%s; figures agreement_table.png, category_agreement.png, error_rate.png)\n",
              static_cast<long long>(r.sample.sample_id), db::audit_samples(w.conn()).size(), out.c_str(),
              format == "both" ? "report.md, report.json" : ("report." + format).c_str());
  return 0;
}

}  // namespace

int RunAudit(int argc, char** argv) {
  static constexpr Subcommand kAuditCommands[] = {
      {"sample", Sample, "draw (or list) the audit sample: --work DB --n 100 --seed S [--strata layer,group] [--layers L3,L4]"},
      {"adjudicate", Adjudicate, "settle a disagreement: ITEM --work DB --verdict pass|reject --adjudicator NAME"},
      {"report", Report, "first-pass error rates and agreement: --work DB --out DIR [--format md|json|both]"},
  };
  return dispatch("covlm audit",
                  "The two-reviewer audit. Reviewers judge the sample blind in the window\n"
                  "(covlm review --work DB --reviewer NAME --audit) or with covlm review mark ITEM ... --audit.",
                  kAuditCommands, argc, argv);
}

}  // namespace covlm::cli
