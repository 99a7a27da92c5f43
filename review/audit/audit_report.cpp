#include "review/audit/audit_report.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <stdexcept>

#include "review/audit/audit_figures.h"

namespace covlm::audit {
namespace {

using ojson = nlohmann::ordered_json;

std::string fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  std::string s = buf;
  // A tiny negative kappa would otherwise print as "-0.000", which reads as a sign that matters.
  if (s.find_first_not_of("-0.") == std::string::npos && s.front() == '-') s.erase(0, 1);
  return s;
}
std::string f3(double v) { return fixed(v, 3); }

// Six decimals is far below anything the report claims, and rounding before nlohmann's shortest
// round-trip printing makes the JSON text a function of the counts alone.
double r6(double v) {
  const double x = std::round(v * 1e6) / 1e6;
  return x == 0.0 ? 0.0 : x;
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string out;
  for (std::size_t i = 0; i < v.size(); ++i) out += (i ? sep : "") + v[i];
  return out;
}

// A value inside a Markdown table cell.
std::string cell(const std::string& s) {
  std::string out;
  for (char ch : s) {
    if (ch == '|') out += "\\|";
    else if (ch == '\n' || ch == '\r') out += ' ';
    else out += ch;
  }
  return out;
}

struct Tally {
  std::int64_t both = 0, rejects = 0, pending = 0;
};

std::string pending_reason(std::int64_t pending, std::int64_t disagreements) {
  return std::to_string(pending) + " of " + std::to_string(disagreements) +
         (disagreements == 1 ? " disagreement" : " disagreements") + " not yet adjudicated";
}

StratumErrorRate error_rate(const std::string& stratum, std::int64_t population, std::int64_t sampled,
                            const Tally& t, std::int64_t disagreements) {
  StratumErrorRate r{stratum, population, sampled, t.both, t.rejects, t.pending, {}};
  r.estimate = wilson_interval(t.rejects, t.both, population);
  if (t.both == 0) {
    // wilson_interval's "no items" does not say whether the stratum drew nothing or is unjudged.
    const std::string why = sampled == 0 ? "no items sampled in this stratum" : "no item judged by both reviewers yet";
    r.estimate.proportion = Statistic::undefined(why);
    r.estimate.wilson95 = Interval::undefined(why);
  } else if (t.pending > 0) {
    // Counting an unadjudicated disagreement either way would bias the rate; say how far it is
    // still open instead (the Markdown gives the range, the JSON the counts).
    r.estimate.proportion = Statistic::undefined(pending_reason(t.pending, disagreements));
    r.estimate.wilson95 = Interval::undefined(r.estimate.proportion.undefined_reason);
  }
  return r;
}

// The category table prints the issue's wording for a rare category rather than "undefined (...)".
std::string category_kappa_text(const Statistic& k) {
  return !k.defined && k.undefined_reason == "too rare for kappa" ? k.undefined_reason : format_statistic(k);
}

ojson stat_json(const Statistic& s) {
  ojson j;
  if (s.defined) {
    j["value"] = r6(s.value);
  } else {
    j["value"] = nullptr;
    j["undefined"] = s.undefined_reason;
  }
  return j;
}

ojson interval_json(const Interval& i) {
  ojson j;
  if (i.defined) {
    j["lower"] = r6(i.lower);
    j["upper"] = r6(i.upper);
  } else {
    j["lower"] = nullptr;
    j["upper"] = nullptr;
    j["undefined"] = i.undefined_reason;
  }
  return j;
}

ojson proportion_json(const ProportionEstimate& e) {
  ojson j;
  j["x"] = e.successes;
  j["n"] = e.trials;
  j["population"] = e.population;
  j["rate"] = stat_json(e.proportion);
  j["wilson95"] = interval_json(e.wilson95);
  j["fpc_applied"] = e.fpc_applied;
  j["fpc_factor"] = r6(e.fpc_factor);
  return j;
}

ojson error_rate_json(const StratumErrorRate& r) {
  ojson j;
  j["stratum"] = r.stratum;
  j["population"] = r.population;
  j["sampled"] = r.sampled;
  j["judged_by_both"] = r.judged_by_both;
  j["rejects"] = r.rejects;
  j["pending_adjudication"] = r.pending;
  j["estimate"] = proportion_json(r.estimate);
  return j;
}

ojson judgement_json(const db::AuditJudgement& a) {
  ojson j;
  j["reviewer"] = a.reviewer;
  j["verdict"] = a.verdict;
  j["categories"] = a.categories;
  j["note"] = a.note;
  j["decided_at"] = a.decided_at;
  return j;
}

std::string verdict_text(const std::string& verdict, const std::vector<std::string>& categories) {
  return categories.empty() ? verdict : verdict + " (" + join(categories, ", ") + ")";
}

std::string fpc_text(const ProportionEstimate& e) {
  if (e.population <= 0 || e.trials == 0) return "no";
  const std::string share = "n/N = " + f3(static_cast<double>(e.trials) / static_cast<double>(e.population));
  return e.fpc_applied ? "yes (" + share + ", factor " + f3(e.fpc_factor) + ")" : "no (" + share + ")";
}

// The rate cell: while disagreements are open, the range the rate can still take.
std::string rate_cell(const StratumErrorRate& r) {
  if (r.pending == 0) return format_statistic(r.estimate.proportion);
  const auto n = static_cast<double>(r.judged_by_both);
  return format_statistic(r.estimate.proportion) + "; between " + f3(static_cast<double>(r.rejects) / n) +
         " and " + f3(static_cast<double>(r.rejects + r.pending) / n);
}

void error_rate_md_row(std::string& md, const StratumErrorRate& r, bool bold) {
  const std::string name = bold ? "**" + cell(r.stratum) + "**" : cell(r.stratum);
  md += "| " + name + " | " + std::to_string(r.rejects) + " | " + std::to_string(r.judged_by_both) + " | " +
        cell(rate_cell(r)) + " | " + cell(format_interval(r.estimate.wilson95)) + " | " + cell(fpc_text(r.estimate)) +
        " |\n";
}

std::string id_list(const std::vector<std::string>& ids) {
  std::vector<std::string> quoted;
  for (const auto& id : ids) quoted.push_back("`" + id + "`");
  return join(quoted, ", ");
}

void write_text(const std::filesystem::path& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f << text;
  f.close();
  if (!f) throw std::runtime_error("cannot write " + p.string());
}

}  // namespace

std::string format_statistic(const Statistic& s) {
  return s.defined ? f3(s.value) : "undefined (" + s.undefined_reason + ")";
}

std::string format_interval(const Interval& i) {
  return i.defined ? "[" + f3(i.lower) + ", " + f3(i.upper) + "]" : "undefined (" + i.undefined_reason + ")";
}

AuditReport build_audit_report(db::Connection& c, const AuditReportOptions& o) {
  if (o.bootstrap_B < 1)
    throw db::AuditError("audit report: bootstrap replicates must be at least 1 (got " +
                         std::to_string(o.bootstrap_B) + ")");
  AuditReport r;
  r.sample = db::require_audit_sample(c, o.sample_id);
  const db::AuditJudgements judged = db::audit_judgements(c, r.sample);
  const auto pair = db::audit_reviewer_pair(judged, o.reviewers);
  r.r1 = pair[0];
  r.r2 = pair[1];
  r.other_version_decisions = judged.other_version_decisions;
  const auto adjudicated = db::adjudications(c, r.sample.sample_id);

  Tally all;
  std::map<std::string, Tally> by_stratum;
  std::map<std::string, std::int64_t> disagreements_in;  // per stratum, for the pending message
  std::vector<VerdictPair> pairs;
  std::vector<ItemCategories> flags;
  std::int64_t r1_rejects = 0, r2_rejects = 0;
  for (const auto& item : r.sample.items) {
    const db::AuditJudgement *a = nullptr, *b = nullptr;
    if (const auto it = judged.by_item.find(item.item_id); it != judged.by_item.end()) {
      if (const auto x = it->second.find(r.r1); x != it->second.end()) a = &x->second;
      if (const auto y = it->second.find(r.r2); y != it->second.end()) b = &y->second;
    }
    if (!a && !b) r.judged_by_none.push_back(item.item_id);
    else if (!b) r.only_r1.push_back(item.item_id);
    else if (!a) r.only_r2.push_back(item.item_id);
    if (!a || !b) continue;

    Tally& t = by_stratum[item.stratum];
    ++t.both;
    ++all.both;
    const bool rej1 = a->verdict == "reject", rej2 = b->verdict == "reject";
    r1_rejects += rej1;
    r2_rejects += rej2;
    pairs.push_back({rej1 ? Verdict::reject : Verdict::pass, rej2 ? Verdict::reject : Verdict::pass});
    flags.push_back({a->categories, b->categories});
    if (rej1 == rej2) {
      t.rejects += rej1;
      all.rejects += rej1;
      continue;
    }
    Disagreement d{item.item_id, item.stratum, *a, *b, std::nullopt};
    ++disagreements_in[item.stratum];
    if (const auto adj = adjudicated.find(item.item_id); adj != adjudicated.end()) {
      d.adjudication = adj->second;
      ++r.adjudicated;
      const bool rejected = adj->second.verdict == "reject";
      t.rejects += rejected;
      all.rejects += rejected;
    } else {
      ++r.pending;
      ++t.pending;
      ++all.pending;
    }
    r.disagreements.push_back(std::move(d));
  }

  r.judged_by_both = all.both;
  r.overall = error_rate("overall", r.sample.pool_size, static_cast<std::int64_t>(r.sample.items.size()), all,
                         static_cast<std::int64_t>(r.disagreements.size()));
  for (const auto& s : r.sample.strata) {
    const Tally t = by_stratum.contains(s.stratum) ? by_stratum.at(s.stratum) : Tally{};
    const std::int64_t dis = disagreements_in.contains(s.stratum) ? disagreements_in.at(s.stratum) : 0;
    r.strata.push_back(error_rate(s.stratum, s.size, s.allocated, t, dis));
  }
  r.reviewer_rates.push_back({r.r1, wilson_interval(r1_rejects, all.both, r.sample.pool_size)});
  r.reviewer_rates.push_back({r.r2, wilson_interval(r2_rejects, all.both, r.sample.pool_size)});

  const AgreementTable table = tabulate(pairs);
  r.agreement = agreement(table);
  r.kappa_bootstrap = bootstrap_kappa(table, o.bootstrap_seed, o.bootstrap_B);

  std::vector<std::string> known;
  std::map<std::string, std::string> labels;
  for (const auto& k : db::issue_categories(c)) {
    known.push_back(k.key);
    labels[k.key] = k.label;
  }
  for (auto& row : category_agreement(flags, known)) {
    const auto l = labels.find(row.category);
    r.categories.push_back({l == labels.end() ? row.category : l->second, std::move(row)});
  }
  return r;
}

std::string format_markdown(const AuditReport& r) {
  const auto& s = r.sample;
  const auto& g = r.agreement;
  const auto& t = g.table;
  const auto n = static_cast<std::int64_t>(s.items.size());
  std::string md;
  md += "# Audit report: sample " + std::to_string(s.sample_id) + "\n\n";

  md += "## Sample\n\n";
  md += "- Pool: N = " + std::to_string(s.pool_size) + " items of " + join(s.layers, ", ") +
        " with a first drafted version; digest `" + s.pool_digest + "`.\n";
  md += "- Drawn: n = " + std::to_string(n) + (n == s.n ? "" : " (asked " + std::to_string(s.n) + ")") +
        ", seed " + std::to_string(s.seed) + ", strata by " +
        (s.strata_spec.empty() ? std::string("none") : join(s.strata_spec, ", ")) + ", at " + s.created_at + ".\n";
  md += "- Reviewers: R1 = " + r.r1 + ", R2 = " + r.r2 + "; each verdict is the reviewer's latest audit decision "
        "on version 1 (the text as first drafted).\n";
  md += "- Judged by both: " + std::to_string(r.judged_by_both) + " of " + std::to_string(n) + "; only " + r.r1 +
        ": " + std::to_string(r.only_r1.size()) + "; only " + r.r2 + ": " + std::to_string(r.only_r2.size()) +
        "; neither: " + std::to_string(r.judged_by_none.size()) + ".\n";
  if (r.other_version_decisions > 0)
    md += "- Left out: " + std::to_string(r.other_version_decisions) +
          " audit decisions on versions after the first.\n";
  md += "\n| stratum | N_h | n_h | judged by both |\n|---|---:|---:|---:|\n";
  for (const auto& h : r.strata)
    md += "| " + cell(h.stratum) + " | " + std::to_string(h.population) + " | " + std::to_string(h.sampled) + " | " +
          std::to_string(h.judged_by_both) + " |\n";
  md += "| **total** | " + std::to_string(s.pool_size) + " | " + std::to_string(n) + " | " +
        std::to_string(r.judged_by_both) + " |\n\n";

  md += "## First-pass error rate\n\n";
  md += "An item did not pass on first inspection when its final label is reject: the common verdict where the "
        "two reviewers agree, the adjudicated label where they differ. Wilson 95% intervals, with the "
        "finite-population correction where n/N >= " + fixed(kFpcMinShare, 2) + ".\n\n";
  md += "| stratum | did not pass | judged by both | rate | Wilson 95% | FPC |\n|---|---:|---:|---|---|---|\n";
  error_rate_md_row(md, r.overall, true);
  for (const auto& h : r.strata) error_rate_md_row(md, h, false);
  md += "\nEach reviewer's reject rate over the " + std::to_string(r.judged_by_both) + " items both judged:\n\n";
  md += "| reviewer | rejects | judged | rate | Wilson 95% |\n|---|---:|---:|---|---|\n";
  for (std::size_t i = 0; i < r.reviewer_rates.size(); ++i) {
    const auto& e = r.reviewer_rates[i].estimate;
    md += "| R" + std::to_string(i + 1) + " " + cell(r.reviewer_rates[i].reviewer) + " | " +
          std::to_string(e.successes) + " | " + std::to_string(e.trials) + " | " +
          cell(format_statistic(e.proportion)) +
          " | " + cell(format_interval(e.wilson95)) + " |\n";
  }
  md += "\n![First-pass error rate with Wilson 95% intervals](" + std::string(kErrorRatePng) + ")\n\n";

  md += "## Agreement on pass/reject\n\n";
  md += "| | R2 " + cell(r.r2) + ": pass | R2 " + cell(r.r2) + ": reject | total |\n|---|---:|---:|---:|\n";
  md += "| **R1 " + cell(r.r1) + ": pass** | a = " + std::to_string(t.a) + " | b = " + std::to_string(t.b) + " | " +
        std::to_string(t.a + t.b) + " |\n";
  md += "| **R1 " + cell(r.r1) + ": reject** | c = " + std::to_string(t.c) + " | d = " + std::to_string(t.d) + " | " +
        std::to_string(t.c + t.d) + " |\n";
  md += "| **total** | " + std::to_string(t.a + t.c) + " | " + std::to_string(t.b + t.d) + " | " +
        std::to_string(t.n()) + " |\n\n";
  const auto& bs = r.kappa_bootstrap;
  std::string boot = format_interval(bs.percentile95);
  if (bs.undefined_replicates > 0)
    boot += "; " + std::to_string(bs.undefined_replicates) + " resamples with undefined kappa left out";
  md += "| statistic | value |\n|---|---|\n";
  md += "| observed agreement p_o | " + cell(format_statistic(g.observed)) + " |\n";
  md += "| chance agreement p_e | " + cell(format_statistic(g.chance)) + " |\n";
  md += "| Cohen's kappa | " + cell(format_statistic(g.kappa)) + " |\n";
  md += "| kappa standard error (Fleiss, Cohen & Everitt) | " + cell(format_statistic(g.kappa_se)) + " |\n";
  md += "| kappa 95% interval (kappa ± 1.96 SE) | " + cell(format_interval(g.kappa_ci95)) + " |\n";
  md += "| kappa 95% bootstrap interval (percentile, B = " + std::to_string(bs.replicates) + ", seed " +
        std::to_string(bs.seed) + ") | " + cell(boot) + " |\n";
  md += "| positive specific agreement (reject), 2d/(2d+b+c) | " + cell(format_statistic(g.positive_agreement)) +
        " |\n";
  md += "| negative specific agreement (pass), 2a/(2a+b+c) | " + cell(format_statistic(g.negative_agreement)) +
        " |\n";
  md += "| PABAK, 2 p_o - 1 | " + cell(format_statistic(g.pabak)) + " |\n";
  md += "| McNemar exact p (b = " + std::to_string(t.b) + ", c = " + std::to_string(t.c) + ") | " +
        cell(format_statistic(g.mcnemar.p_value)) + " |\n";
  md += "\n![Agreement table](" + std::string(kAgreementTablePng) + ")\n\n";

  md += "## Issue categories\n\n";
  md += "Flags over the " + std::to_string(r.judged_by_both) +
        " items both judged; kappa only when each reviewer flagged the category at least " +
        std::to_string(kMinFlagsForKappa) + " times.\n\n";
  md += "| category | " + cell(r.r1) + " | " + cell(r.r2) + " | both | positive agreement | kappa |\n";
  md += "|---|---:|---:|---:|---|---|\n";
  for (const auto& row : r.categories) {
    const auto& a = row.agreement;
    md += "| " + cell(row.label) + " | " + std::to_string(a.r1_flagged) + " | " + std::to_string(a.r2_flagged) +
          " | " + std::to_string(a.both_flagged) + " | " + cell(format_statistic(a.positive_agreement)) + " | " +
          cell(category_kappa_text(a.kappa)) + " |\n";
  }
  md += "\n![Per-category agreement](" + std::string(kCategoryAgreementPng) + ")\n\n";

  md += "## Disagreements\n\n";
  if (r.disagreements.empty()) {
    md += "None: the two reviewers gave every item they both judged the same verdict.\n";
  } else {
    md += std::to_string(r.disagreements.size()) + " items with different verdicts; " +
          std::to_string(r.adjudicated) + " adjudicated, " + std::to_string(r.pending) +
          " pending (`covlm audit adjudicate`).\n\n";
    md += "| item | stratum | " + cell(r.r1) + " | " + cell(r.r2) + " | final label |\n|---|---|---|---|---|\n";
    for (const auto& d : r.disagreements) {
      const std::string final_label =
          d.adjudication ? verdict_text(d.adjudication->verdict, d.adjudication->categories) + ", by " +
                               d.adjudication->adjudicator
                         : "pending";
      md += "| `" + d.item_id + "` | " + cell(d.stratum) + " | " + cell(verdict_text(d.r1.verdict, d.r1.categories)) +
            " | " + cell(verdict_text(d.r2.verdict, d.r2.categories)) + " | " + cell(final_label) + " |\n";
    }
  }
  if (!r.only_r1.empty() || !r.only_r2.empty() || !r.judged_by_none.empty()) {
    md += "\n## Not yet judged by both\n\n";
    if (!r.only_r1.empty())
      md += "- Only " + r.r1 + " (" + std::to_string(r.only_r1.size()) + "): " + id_list(r.only_r1) + "\n";
    if (!r.only_r2.empty())
      md += "- Only " + r.r2 + " (" + std::to_string(r.only_r2.size()) + "): " + id_list(r.only_r2) + "\n";
    if (!r.judged_by_none.empty())
      md += "- Neither (" + std::to_string(r.judged_by_none.size()) + "): " + id_list(r.judged_by_none) + "\n";
  }
  return md;
}

nlohmann::ordered_json to_json(const AuditReport& r) {
  const auto& s = r.sample;
  ojson j;
  j["report"] = "covlm audit report";
  j["format_version"] = 1;

  ojson sample;
  sample["sample_id"] = s.sample_id;
  sample["seed"] = s.seed;
  sample["n_requested"] = s.n;
  sample["n"] = s.items.size();
  sample["layers"] = s.layers;
  sample["strata_spec"] = s.strata_spec;
  sample["pool_size"] = s.pool_size;
  sample["pool_digest"] = s.pool_digest;
  sample["created_at"] = s.created_at;
  ojson strata = ojson::array();
  for (const auto& h : s.strata)
    strata.push_back({{"stratum", h.stratum}, {"size", h.size}, {"allocated", h.allocated}});
  sample["strata"] = std::move(strata);
  j["sample"] = std::move(sample);

  j["reviewers"] = {{"r1", r.r1}, {"r2", r.r2}};
  j["coverage"] = {{"sampled", s.items.size()},
                   {"judged_by_both", r.judged_by_both},
                   {"only_r1", r.only_r1},
                   {"only_r2", r.only_r2},
                   {"judged_by_none", r.judged_by_none},
                   {"other_version_decisions", r.other_version_decisions}};

  ojson err;
  err["definition"] =
      "final label reject: the common verdict where the reviewers agree, the adjudicated label where they differ";
  err["overall"] = error_rate_json(r.overall);
  ojson per = ojson::array();
  for (const auto& h : r.strata) per.push_back(error_rate_json(h));
  err["strata"] = std::move(per);
  ojson rates = ojson::array();
  for (const auto& rr : r.reviewer_rates) {
    ojson x;
    x["reviewer"] = rr.reviewer;
    x["reject_rate"] = proportion_json(rr.estimate);
    rates.push_back(std::move(x));
  }
  err["reviewer_reject_rates"] = std::move(rates);
  j["error_rate"] = std::move(err);

  const auto& g = r.agreement;
  ojson ag;
  ag["table"] = {{"a", g.table.a}, {"b", g.table.b}, {"c", g.table.c}, {"d", g.table.d}, {"n", g.table.n()}};
  ag["observed"] = stat_json(g.observed);
  ag["chance"] = stat_json(g.chance);
  ag["kappa"] = stat_json(g.kappa);
  ag["kappa_se_fce"] = stat_json(g.kappa_se);
  ag["kappa_ci95"] = interval_json(g.kappa_ci95);
  ag["kappa_bootstrap95"] = {{"seed", r.kappa_bootstrap.seed},
                             {"replicates", r.kappa_bootstrap.replicates},
                             {"undefined_replicates", r.kappa_bootstrap.undefined_replicates},
                             {"interval", interval_json(r.kappa_bootstrap.percentile95)}};
  ag["positive_agreement"] = stat_json(g.positive_agreement);
  ag["negative_agreement"] = stat_json(g.negative_agreement);
  ag["pabak"] = stat_json(g.pabak);
  ag["mcnemar_exact"] = {{"b", g.table.b},
                         {"c", g.table.c},
                         {"discordant", g.mcnemar.discordant},
                         {"p_value", stat_json(g.mcnemar.p_value)}};
  j["agreement"] = std::move(ag);

  ojson cats = ojson::array();
  for (const auto& row : r.categories) {
    const auto& a = row.agreement;
    ojson x;
    x["category"] = a.category;
    x["label"] = row.label;
    x["r1_flagged"] = a.r1_flagged;
    x["r2_flagged"] = a.r2_flagged;
    x["both_flagged"] = a.both_flagged;
    x["positive_agreement"] = stat_json(a.positive_agreement);
    x["kappa"] = stat_json(a.kappa);
    cats.push_back(std::move(x));
  }
  j["categories"] = std::move(cats);

  ojson dis = ojson::array();
  for (const auto& d : r.disagreements) {
    ojson x;
    x["item_id"] = d.item_id;
    x["stratum"] = d.stratum;
    x["r1"] = judgement_json(d.r1);
    x["r2"] = judgement_json(d.r2);
    if (d.adjudication) {
      const auto& a = *d.adjudication;
      x["adjudication"] = {{"verdict", a.verdict},
                           {"categories", a.categories},
                           {"note", a.note},
                           {"adjudicator", a.adjudicator},
                           {"decided_at", a.decided_at}};
    } else {
      x["adjudication"] = nullptr;
    }
    dis.push_back(std::move(x));
  }
  j["disagreements"] = std::move(dis);
  j["adjudicated"] = r.adjudicated;
  j["pending_adjudication"] = r.pending;
  return j;
}

void write_audit_report(const AuditReport& report, const std::filesystem::path& out_dir, const std::string& format) {
  if (format != "md" && format != "json" && format != "both")
    throw std::invalid_argument("audit report format '" + format + "': expected md, json or both");
  std::filesystem::create_directories(out_dir);
  if (format != "json") write_text(out_dir / "report.md", format_markdown(report));
  if (format != "md") write_text(out_dir / "report.json", to_json(report).dump(2) + "\n");
  write_audit_figures(report, out_dir);
}

}  // namespace covlm::audit
