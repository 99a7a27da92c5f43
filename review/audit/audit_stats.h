// Statistics for the two-reviewer audit: the first-pass error rate with its Wilson
// interval, two-reviewer agreement on pass/reject, and agreement per issue category.
// Pure functions over counts; the audit commands gather the counts from the work database.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace covlm::audit {

// A statistic that may not exist for the data at hand. Reports print the reason instead of a
// number, so no NaN or infinity ever reaches a report or a JSON file.
struct Statistic {
  bool defined = false;
  double value = 0.0;
  std::string undefined_reason;

  static Statistic of(double value);
  static Statistic undefined(std::string reason);
};

struct Interval {
  bool defined = false;
  double lower = 0.0, upper = 0.0;
  std::string undefined_reason;

  static Interval of(double lower, double upper);
  static Interval undefined(std::string reason);
};

// The two-sided 95% normal quantile, as the issue states it (kappa ± 1.96·SE).
inline constexpr double kZ95 = 1.96;

// ---------------------------------------------------------------------------------------------
// Error rate x/n.

struct ProportionEstimate {
  std::int64_t successes = 0, trials = 0;
  std::int64_t population = 0;  // N; 0 when unknown (no finite-population correction)
  Statistic proportion;
  Interval wilson95;
  bool fpc_applied = false;  // true when n/N >= kFpcMinShare
  double fpc_factor = 1.0;   // (N − n)/(N − 1) when applied, else 1
};

// Below this sampling share the correction changes the interval by under ~2.5%, and reports
// are easier to compare when small samples carry the textbook interval.
inline constexpr double kFpcMinShare = 0.05;

// Wilson score interval for x successes in n trials, optionally drawn without replacement from
// a population of N items (N = 0: unknown or infinite). Throws std::invalid_argument when
// x < 0, x > n, or 0 < N < n.
ProportionEstimate wilson_interval(std::int64_t successes, std::int64_t trials,
                                   std::int64_t population = 0);

// ---------------------------------------------------------------------------------------------
// Two reviewers, one pass/reject verdict each per item.

enum class Verdict { pass, reject };
struct VerdictPair {
  Verdict r1 = Verdict::pass, r2 = Verdict::pass;
};

// The 2x2 table, rows = reviewer 1, columns = reviewer 2, pass first:
//                 R2 pass   R2 reject
//   R1 pass          a          b
//   R1 reject        c          d
// "Positive" is reject throughout: the error class the audit estimates.
struct AgreementTable {
  std::int64_t a = 0;  // both pass
  std::int64_t b = 0;  // R1 pass, R2 reject
  std::int64_t c = 0;  // R1 reject, R2 pass
  std::int64_t d = 0;  // both reject
  std::int64_t n() const { return a + b + c + d; }
};

AgreementTable tabulate(std::span<const VerdictPair> items);

struct McNemarTest {
  std::int64_t discordant = 0;  // b + c
  Statistic p_value;            // exact two-sided; 1 when there are no discordant pairs
};

struct AgreementStats {
  AgreementTable table;
  Statistic observed;  // p_o = (a + d)/n
  Statistic chance;    // p_e from the reviewers' marginals
  Statistic kappa;     // Cohen's (p_o − p_e)/(1 − p_e)
  Statistic kappa_se;  // Fleiss, Cohen & Everitt (1969), not assuming kappa = 0
  Interval kappa_ci95;                // kappa ± 1.96·SE
  Statistic positive_agreement;       // 2d/(2d + b + c): agreement on rejects
  Statistic negative_agreement;       // 2a/(2a + b + c): agreement on passes
  Statistic pabak;                    // 2·p_o − 1
  McNemarTest mcnemar;
};

// Throws std::invalid_argument on a negative cell.
AgreementStats agreement(const AgreementTable& table);

// Exact two-sided sign test on b vs c: p = min(1, 2·P[X <= min(b, c)]), X ~ Bin(b + c, 1/2).
McNemarTest mcnemar_exact(std::int64_t b, std::int64_t c);

struct BootstrapInterval {
  std::uint64_t seed = 0;
  int replicates = 0;            // B resamples drawn
  int undefined_replicates = 0;  // resamples in which kappa is undefined; left out of the interval
  Interval percentile95;
};

// Percentile bootstrap for kappa: resamples the n item pairs with replacement B times. The same
// table, seed and B give the same interval on every platform (own PRNG, own range mapping).
// Throws std::invalid_argument when replicates < 1.
BootstrapInterval bootstrap_kappa(const AgreementTable& table, std::uint64_t seed,
                                  int replicates = 2000);

// ---------------------------------------------------------------------------------------------
// Per issue category.

// The categories each reviewer flagged on one item (duplicates within a list count once).
struct ItemCategories {
  std::vector<std::string> r1, r2;
};

struct CategoryAgreement {
  std::string category;
  std::int64_t r1_flagged = 0, r2_flagged = 0, both_flagged = 0;
  Statistic positive_agreement;  // 2·both/(r1 + r2)
  Statistic kappa;               // over all items; only when each reviewer flagged it >= 5 times
};

// Below this, kappa for a category swings by tenths with a single item and is not reported.
inline constexpr std::int64_t kMinFlagsForKappa = 5;

// One row per category: the known categories first in the given order (so categories nobody
// flagged still appear), then any other flagged category in ascending order.
std::vector<CategoryAgreement> category_agreement(std::span<const ItemCategories> items,
                                                  std::span<const std::string> known = {});

}  // namespace covlm::audit
