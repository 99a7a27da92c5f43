#include "review/audit/audit_stats.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <set>
#include <stdexcept>
#include <utility>

#include "builder/util/rng.h"

namespace covlm::audit {

Statistic Statistic::of(double value) { return {true, value, {}}; }
Statistic Statistic::undefined(std::string reason) { return {false, 0.0, std::move(reason)}; }
Interval Interval::of(double lower, double upper) { return {true, lower, upper, {}}; }
Interval Interval::undefined(std::string reason) { return {false, 0.0, 0.0, std::move(reason)}; }

namespace {

constexpr const char* kNoItems = "no items";
constexpr const char* kOneVerdict =
    "chance agreement is 1: both reviewers gave one verdict to every item";

double ratio(std::int64_t num, std::int64_t den) {
  return static_cast<double>(num) / static_cast<double>(den);
}

// Kappa and its FCE standard error share the marginals, so both come from one place.
struct KappaParts {
  Statistic kappa, se;
  double p_o = 0, p_e = 0;
};

KappaParts kappa_parts(const AgreementTable& t) {
  KappaParts out;
  const std::int64_t n = t.n();
  if (n == 0) {
    out.kappa = out.se = Statistic::undefined(kNoItems);
    return out;
  }
  // Exact integer test for p_e == 1, so a table with a single verdict is never mistaken for a
  // near-degenerate one by rounding.
  const std::int64_t pe_num = (t.a + t.b) * (t.a + t.c) + (t.c + t.d) * (t.b + t.d);
  out.p_o = ratio(t.a + t.d, n);
  out.p_e = static_cast<double>(pe_num) / (static_cast<double>(n) * static_cast<double>(n));
  if (pe_num == n * n) {
    out.kappa = out.se = Statistic::undefined(kOneVerdict);
    return out;
  }
  const double k = (out.p_o - out.p_e) / (1.0 - out.p_e);
  out.kappa = Statistic::of(k);

  // Fleiss, Cohen & Everitt (1969), the large-sample variance of kappa when kappa != 0 (Fleiss,
  // Statistical Methods for Rates and Proportions, eq. 18.13), with i = R1's row, j = R2's column:
  //   var = [ sum_i p_ii (1 − (p_i. + p_.i)(1 − k))^2
  //           + (1 − k)^2 sum_{i != j} p_ij (p_.i + p_j.)^2
  //           − (k − p_e (1 − k))^2 ] / (n (1 − p_e)^2)
  const std::array<std::array<double, 2>, 2> p = {{{ratio(t.a, n), ratio(t.b, n)},
                                                    {ratio(t.c, n), ratio(t.d, n)}}};
  const std::array<double, 2> row = {p[0][0] + p[0][1], p[1][0] + p[1][1]};
  const std::array<double, 2> col = {p[0][0] + p[1][0], p[0][1] + p[1][1]};
  double sum = 0;
  for (std::size_t i = 0; i < 2; ++i) {
    sum += p[i][i] * std::pow(1.0 - (row[i] + col[i]) * (1.0 - k), 2);
    const std::size_t j = 1 - i;
    sum += std::pow(1.0 - k, 2) * p[i][j] * std::pow(col[i] + row[j], 2);
  }
  sum -= std::pow(k - out.p_e * (1.0 - k), 2);
  // Perfect agreement makes the bracket zero up to rounding; never take the root of -1e-17.
  const double var = std::max(0.0, sum) / (static_cast<double>(n) * std::pow(1.0 - out.p_e, 2));
  out.se = Statistic::of(std::sqrt(var));
  return out;
}

Statistic share(std::int64_t num, std::int64_t den, const char* reason_if_zero) {
  return den == 0 ? Statistic::undefined(reason_if_zero) : Statistic::of(ratio(num, den));
}

// Type-7 (linear interpolation) quantile of sorted values, the default of R and NumPy.
double quantile(const std::vector<double>& sorted, double q) {
  const double h = q * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(h));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (h - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}

}  // namespace

ProportionEstimate wilson_interval(std::int64_t successes, std::int64_t trials,
                                   std::int64_t population) {
  if (successes < 0 || trials < successes || population < 0 ||
      (population > 0 && population < trials))
    throw std::invalid_argument("wilson_interval: need 0 <= x <= n and N = 0 or N >= n");
  ProportionEstimate out;
  out.successes = successes;
  out.trials = trials;
  out.population = population;
  if (trials == 0) {
    out.proportion = Statistic::undefined(kNoItems);
    out.wilson95 = Interval::undefined(kNoItems);
    return out;
  }
  const double n = static_cast<double>(trials), p = ratio(successes, trials);
  out.proportion = Statistic::of(p);
  if (population > 0 && ratio(trials, population) >= kFpcMinShare) {
    out.fpc_applied = true;
    out.fpc_factor = population == 1 ? 0.0 : ratio(population - trials, population - 1);
  }
  // Wilson inverts the score test |p − π| <= z·sqrt(Var p). Drawing without replacement shrinks
  // Var p from π(1 − π)/n to π(1 − π)/n · f with f = (N − n)/(N − 1); inverting that test gives
  // Wilson's formula with z² replaced by z²·f wherever it appears. A census (n = N) has f = 0
  // and the interval collapses to the observed rate, as it should.
  const double z2 = kZ95 * kZ95 * out.fpc_factor;
  const double denom = 1.0 + z2 / n;
  const double center = (p + z2 / (2 * n)) / denom;
  const double half = std::sqrt(z2 * (p * (1 - p) / n + z2 / (4 * n * n))) / denom;
  out.wilson95 = Interval::of(std::max(0.0, center - half), std::min(1.0, center + half));
  return out;
}

AgreementTable tabulate(std::span<const VerdictPair> items) {
  AgreementTable t;
  for (const auto& [r1, r2] : items) {
    if (r1 == Verdict::pass) ++(r2 == Verdict::pass ? t.a : t.b);
    else ++(r2 == Verdict::pass ? t.c : t.d);
  }
  return t;
}

McNemarTest mcnemar_exact(std::int64_t b, std::int64_t c) {
  if (b < 0 || c < 0) throw std::invalid_argument("mcnemar_exact: negative count");
  McNemarTest out;
  out.discordant = b + c;
  if (out.discordant == 0) {
    out.p_value = Statistic::of(1.0);
    return out;
  }
  // P[X <= k] summed in log space: 2^-m underflows a double beyond m ≈ 1074 discordant pairs.
  const std::int64_t m = out.discordant, k = std::min(b, c);
  std::vector<double> log_terms;
  double log_choose = 0;  // log C(m, 0)
  for (std::int64_t i = 0; i <= k; ++i) {
    if (i > 0)
      log_choose += std::log(static_cast<double>(m - i + 1)) - std::log(static_cast<double>(i));
    log_terms.push_back(log_choose - static_cast<double>(m) * std::log(2.0));
  }
  const double top = log_terms.back();  // k <= m/2, so the last term is the largest
  double scaled = 0;
  for (double lt : log_terms) scaled += std::exp(lt - top);
  out.p_value = Statistic::of(std::min(1.0, 2.0 * std::exp(top) * scaled));
  return out;
}

AgreementStats agreement(const AgreementTable& t) {
  if (t.a < 0 || t.b < 0 || t.c < 0 || t.d < 0)
    throw std::invalid_argument("agreement: negative cell in the 2x2 table");
  AgreementStats out;
  out.table = t;
  const std::int64_t n = t.n();
  const KappaParts kp = kappa_parts(t);
  out.observed = n == 0 ? Statistic::undefined(kNoItems) : Statistic::of(kp.p_o);
  out.chance = n == 0 ? Statistic::undefined(kNoItems) : Statistic::of(kp.p_e);
  out.kappa = kp.kappa;
  out.kappa_se = kp.se;
  if (kp.kappa.defined) {
    // Kappa lives in [-1, 1]; the normal approximation can step outside it near the ends.
    const double half = kZ95 * kp.se.value;
    out.kappa_ci95 = Interval::of(std::max(-1.0, kp.kappa.value - half),
                                  std::min(1.0, kp.kappa.value + half));
  } else {
    out.kappa_ci95 = Interval::undefined(kp.kappa.undefined_reason);
  }
  out.positive_agreement =
      share(2 * t.d, 2 * t.d + t.b + t.c, "neither reviewer rejected any item");
  out.negative_agreement =
      share(2 * t.a, 2 * t.a + t.b + t.c, "neither reviewer passed any item");
  out.pabak = n == 0 ? Statistic::undefined(kNoItems) : Statistic::of(2 * kp.p_o - 1);
  out.mcnemar = mcnemar_exact(t.b, t.c);
  return out;
}

BootstrapInterval bootstrap_kappa(const AgreementTable& t, std::uint64_t seed, int replicates) {
  if (replicates < 1) throw std::invalid_argument("bootstrap_kappa: replicates must be >= 1");
  BootstrapInterval out;
  out.seed = seed;
  out.replicates = replicates;
  const std::int64_t n = t.n();
  if (n == 0) {
    out.percentile95 = Interval::undefined(kNoItems);
    return out;
  }
  // Item u in [0, n) stands for the u-th pair with the pairs listed cell by cell (a, b, c, d).
  // Resampling pairs only needs their cells, and this order makes the result depend on the
  // table alone, not on the order the database returned the items in.
  const std::array<std::uint64_t, 3> ends = {static_cast<std::uint64_t>(t.a),
                                             static_cast<std::uint64_t>(t.a + t.b),
                                             static_cast<std::uint64_t>(t.a + t.b + t.c)};
  Rng rng(seed);
  std::vector<double> kappas;
  kappas.reserve(static_cast<std::size_t>(replicates));
  for (int r = 0; r < replicates; ++r) {
    AgreementTable s;
    for (std::int64_t i = 0; i < n; ++i) {
      const std::uint64_t u = rng.below(static_cast<std::uint64_t>(n));
      ++(u < ends[0] ? s.a : u < ends[1] ? s.b : u < ends[2] ? s.c : s.d);
    }
    const Statistic k = kappa_parts(s).kappa;
    if (k.defined) kappas.push_back(k.value);
    else ++out.undefined_replicates;
  }
  if (kappas.empty()) {
    out.percentile95 = Interval::undefined("kappa is undefined in every resample: " +
                                           std::string(kOneVerdict));
    return out;
  }
  std::sort(kappas.begin(), kappas.end());
  out.percentile95 = Interval::of(quantile(kappas, 0.025), quantile(kappas, 0.975));
  return out;
}

std::vector<CategoryAgreement> category_agreement(std::span<const ItemCategories> items,
                                                  std::span<const std::string> known) {
  struct Counts {
    std::int64_t r1 = 0, r2 = 0, both = 0;
  };
  std::map<std::string, Counts> counts;
  for (const auto& item : items) {
    const std::set<std::string> s1(item.r1.begin(), item.r1.end());
    const std::set<std::string> s2(item.r2.begin(), item.r2.end());
    for (const auto& cat : s1) {
      ++counts[cat].r1;
      if (s2.contains(cat)) ++counts[cat].both;
    }
    for (const auto& cat : s2) ++counts[cat].r2;
  }
  std::vector<std::string> order(known.begin(), known.end());
  for (const auto& [cat, _] : counts)
    if (std::find(known.begin(), known.end(), cat) == known.end()) order.push_back(cat);

  const auto n = static_cast<std::int64_t>(items.size());
  std::vector<CategoryAgreement> out;
  for (const auto& cat : order) {
    const Counts c = counts.contains(cat) ? counts.at(cat) : Counts{};
    CategoryAgreement row{cat, c.r1, c.r2, c.both, {}, {}};
    row.positive_agreement = share(2 * c.both, c.r1 + c.r2, "neither reviewer flagged it");
    if (c.r1 < kMinFlagsForKappa || c.r2 < kMinFlagsForKappa) {
      row.kappa = Statistic::undefined("too rare for kappa");
    } else {
      // Flagged plays the part of reject: a = neither, b = only R2, c = only R1, d = both.
      const AgreementTable t{n - c.r1 - c.r2 + c.both, c.r2 - c.both, c.r1 - c.both, c.both};
      row.kappa = kappa_parts(t).kappa;
    }
    out.push_back(std::move(row));
  }
  return out;
}

}  // namespace covlm::audit
