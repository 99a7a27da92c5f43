#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "review/audit/audit_stats.h"

namespace covlm::audit {
namespace {

constexpr double kTol = 5e-4;  // the issue quotes three decimals

TEST(AuditStats, WorkedExampleMatchesTheIssue) {
  const AgreementStats s = agreement({86, 3, 5, 6});
  ASSERT_TRUE(s.kappa.defined && s.kappa_se.defined && s.kappa_ci95.defined);
  EXPECT_NEAR(s.observed.value, 0.920, kTol);
  EXPECT_NEAR(s.chance.value, 0.820, kTol);
  EXPECT_NEAR(s.kappa.value, 0.556, kTol);
  EXPECT_NEAR(s.kappa_se.value, 0.140, kTol);
  EXPECT_NEAR(s.kappa_ci95.lower, 0.283, kTol);
  EXPECT_NEAR(s.kappa_ci95.upper, 0.830, kTol);
  EXPECT_NEAR(s.positive_agreement.value, 0.600, kTol);
  EXPECT_NEAR(s.negative_agreement.value, 0.956, kTol);
  EXPECT_NEAR(s.pabak.value, 0.840, kTol);
  EXPECT_EQ(s.mcnemar.discordant, 8);
  EXPECT_NEAR(s.mcnemar.p_value.value, 0.727, kTol);
  EXPECT_DOUBLE_EQ(s.mcnemar.p_value.value, 2.0 * 93.0 / 256.0);  // 2·(1+8+28+56)/2^8
}

TEST(AuditStats, TabulateFollowsTheCellConvention) {
  using V = Verdict;
  const std::vector<VerdictPair> items = {{V::pass, V::pass}, {V::pass, V::reject},
                                          {V::reject, V::pass}, {V::reject, V::pass},
                                          {V::reject, V::reject}};
  const AgreementTable t = tabulate(items);
  EXPECT_EQ(t.a, 1);
  EXPECT_EQ(t.b, 1);  // R1 pass, R2 reject
  EXPECT_EQ(t.c, 2);  // R1 reject, R2 pass
  EXPECT_EQ(t.d, 1);
  EXPECT_EQ(t.n(), 5);
}

TEST(AuditStats, WilsonIntervalsOfTheIssue) {
  struct Case {
    int x;
    double lo, hi;
  };
  for (const Case& c : {Case{0, 0.000, 0.037}, Case{3, 0.010, 0.085}, Case{8, 0.041, 0.150},
                        Case{15, 0.093, 0.233}}) {
    SCOPED_TRACE(c.x);
    const ProportionEstimate e = wilson_interval(c.x, 100);
    ASSERT_TRUE(e.wilson95.defined);
    EXPECT_FALSE(e.fpc_applied);
    EXPECT_DOUBLE_EQ(e.proportion.value, c.x / 100.0);
    EXPECT_NEAR(e.wilson95.lower, c.lo, kTol);
    EXPECT_NEAR(e.wilson95.upper, c.hi, kTol);
  }
  EXPECT_EQ(wilson_interval(0, 100).wilson95.lower, 0.0);  // clamped, never -1e-18
}

TEST(AuditStats, FinitePopulationCorrectionNarrowsWhenTheSampleIsARealShare) {
  const ProportionEstimate plain = wilson_interval(8, 100);
  const ProportionEstimate quarter = wilson_interval(8, 100, 400);
  ASSERT_TRUE(quarter.fpc_applied);
  EXPECT_NEAR(quarter.fpc_factor, 300.0 / 399.0, 1e-12);
  EXPECT_GT(quarter.wilson95.lower, plain.wilson95.lower);
  EXPECT_LT(quarter.wilson95.upper, plain.wilson95.upper);
  EXPECT_LT(quarter.wilson95.lower, 0.08);
  EXPECT_GT(quarter.wilson95.upper, 0.08);

  const ProportionEstimate tiny_share = wilson_interval(8, 100, 5000);  // 2% < 5%
  EXPECT_FALSE(tiny_share.fpc_applied);
  EXPECT_DOUBLE_EQ(tiny_share.wilson95.lower, plain.wilson95.lower);
  EXPECT_DOUBLE_EQ(tiny_share.wilson95.upper, plain.wilson95.upper);

  const ProportionEstimate census = wilson_interval(8, 100, 100);
  EXPECT_NEAR(census.wilson95.lower, 0.08, 1e-12);
  EXPECT_NEAR(census.wilson95.upper, 0.08, 1e-12);
}

TEST(AuditStats, WilsonRejectsImpossibleCountsAndLeavesEmptyUndefined) {
  EXPECT_THROW(wilson_interval(5, 4), std::invalid_argument);
  EXPECT_THROW(wilson_interval(1, 10, 5), std::invalid_argument);
  const ProportionEstimate e = wilson_interval(0, 0);
  EXPECT_FALSE(e.proportion.defined);
  EXPECT_FALSE(e.wilson95.defined);
  EXPECT_FALSE(e.wilson95.undefined_reason.empty());
}

TEST(AuditStats, KappaUndefinedNotNanWhenEveryItemHasOneVerdict) {
  for (const AgreementTable t : {AgreementTable{100, 0, 0, 0}, AgreementTable{0, 0, 0, 40}}) {
    const AgreementStats s = agreement(t);
    EXPECT_FALSE(s.kappa.defined);
    EXPECT_EQ(s.kappa.value, 0.0);
    EXPECT_EQ(s.kappa.undefined_reason,
              "chance agreement is 1: both reviewers gave one verdict to every item");
    EXPECT_FALSE(s.kappa_se.defined);
    EXPECT_FALSE(s.kappa_ci95.defined);
    EXPECT_TRUE(s.observed.defined);
    EXPECT_DOUBLE_EQ(s.observed.value, 1.0);
    EXPECT_DOUBLE_EQ(s.pabak.value, 1.0);
    EXPECT_DOUBLE_EQ(s.mcnemar.p_value.value, 1.0);
    const BootstrapInterval boot = bootstrap_kappa(t, 1, 50);
    EXPECT_FALSE(boot.percentile95.defined);
    EXPECT_EQ(boot.undefined_replicates, 50);
  }
  const AgreementStats all_pass = agreement({100, 0, 0, 0});
  EXPECT_FALSE(all_pass.positive_agreement.defined);  // nobody rejected anything
  EXPECT_DOUBLE_EQ(all_pass.negative_agreement.value, 1.0);

  const AgreementStats empty = agreement({});
  for (const Statistic* st : {&empty.observed, &empty.chance, &empty.kappa, &empty.kappa_se,
                              &empty.positive_agreement, &empty.negative_agreement, &empty.pabak}) {
    EXPECT_FALSE(st->defined);
    EXPECT_FALSE(std::isnan(st->value));
    EXPECT_FALSE(st->undefined_reason.empty());
  }
}

TEST(AuditStats, PerfectAgreementHasZeroStandardError) {
  const AgreementStats s = agreement({90, 0, 0, 10});
  EXPECT_DOUBLE_EQ(s.kappa.value, 1.0);
  EXPECT_NEAR(s.kappa_se.value, 0.0, 1e-9);
  EXPECT_LE(s.kappa_ci95.upper, 1.0);
}

TEST(AuditStats, McNemarExactSurvivesManyDiscordantPairs) {
  // 2^-1300 underflows; log space keeps the tail. Normal approximation: z ≈ 100/√1300,
  // p ≈ 0.006.
  const McNemarTest t = mcnemar_exact(600, 700);
  ASSERT_TRUE(t.p_value.defined);
  EXPECT_NEAR(t.p_value.value, 0.006, 0.001);
  EXPECT_DOUBLE_EQ(mcnemar_exact(5, 5).p_value.value, 1.0);  // capped at 1
  EXPECT_DOUBLE_EQ(mcnemar_exact(0, 0).p_value.value, 1.0);
  EXPECT_DOUBLE_EQ(mcnemar_exact(0, 4).p_value.value, 2.0 / 16.0);
}

TEST(AuditStats, BootstrapReproducibleFromItsSeed) {
  const AgreementTable t{86, 3, 5, 6};
  const BootstrapInterval first = bootstrap_kappa(t, 20240601);
  const BootstrapInterval again = bootstrap_kappa(t, 20240601);
  const BootstrapInterval other = bootstrap_kappa(t, 20240602);
  ASSERT_TRUE(first.percentile95.defined);
  EXPECT_EQ(first.replicates, 2000);
  EXPECT_EQ(first.percentile95.lower, again.percentile95.lower);
  EXPECT_EQ(first.percentile95.upper, again.percentile95.upper);
  EXPECT_EQ(first.undefined_replicates, again.undefined_replicates);
  EXPECT_TRUE(first.percentile95.lower != other.percentile95.lower ||
              first.percentile95.upper != other.percentile95.upper);
  // Pinned: any change in the PRNG, the range mapping or the resampling order moves these.
  // They sit near the analytic interval [0.283, 0.830], as they should for n = 100.
  EXPECT_NEAR(first.percentile95.lower, 0.22961968292471657, 1e-12);
  EXPECT_NEAR(first.percentile95.upper, 0.79955394537584412, 1e-12);
  EXPECT_EQ(first.undefined_replicates, 0);
  EXPECT_THROW(bootstrap_kappa(t, 1, 0), std::invalid_argument);
}

TEST(AuditStats, CategoryAgreementCountsAndTooRareKappa) {
  // 20 items. "action": R1 flags items 0-5, R2 items 1-7 (both on 1-5).
  // "grounding": R1 flags items 0-2, R2 items 0-7: R1 below 5, so no kappa.
  std::vector<ItemCategories> items(20);
  for (int i = 0; i < 20; ++i) {
    auto& it = items[static_cast<std::size_t>(i)];
    if (i <= 5) it.r1.push_back("action");
    if (i >= 1 && i <= 7) it.r2.push_back("action");
    if (i <= 2) it.r1.push_back("grounding");
    if (i <= 7) it.r2.push_back("grounding");
  }
  items[0].r1.push_back("action");  // a repeated flag on one item counts once
  const std::vector<std::string> known = {"scene overview", "action", "grounding"};
  const auto rows = category_agreement(items, known);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].category, "scene overview");
  EXPECT_EQ(rows[0].r1_flagged + rows[0].r2_flagged, 0);
  EXPECT_FALSE(rows[0].positive_agreement.defined);
  EXPECT_EQ(rows[0].kappa.undefined_reason, "too rare for kappa");

  const CategoryAgreement& action = rows[1];
  EXPECT_EQ(action.r1_flagged, 6);
  EXPECT_EQ(action.r2_flagged, 7);
  EXPECT_EQ(action.both_flagged, 5);
  EXPECT_DOUBLE_EQ(action.positive_agreement.value, 10.0 / 13.0);
  // a = 12, b = 2, c = 1, d = 5: p_o = 0.85, p_e = 0.7·0.65 + 0.3·0.35 = 0.56.
  ASSERT_TRUE(action.kappa.defined);
  EXPECT_NEAR(action.kappa.value, (0.85 - 0.56) / 0.44, 1e-12);

  const CategoryAgreement& grounding = rows[2];
  EXPECT_EQ(grounding.r1_flagged, 3);
  EXPECT_EQ(grounding.r2_flagged, 8);
  EXPECT_EQ(grounding.both_flagged, 3);
  EXPECT_FALSE(grounding.kappa.defined);
  EXPECT_EQ(grounding.kappa.undefined_reason, "too rare for kappa");
}

TEST(AuditStats, CategoriesOutsideTheKnownListFollowInOrder) {
  const std::vector<ItemCategories> items = {{{"zeta", "other"}, {"alpha"}}};
  const std::vector<std::string> known = {"other"};
  const auto rows = category_agreement(items, known);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].category, "other");
  EXPECT_EQ(rows[1].category, "alpha");
  EXPECT_EQ(rows[2].category, "zeta");
  EXPECT_DOUBLE_EQ(rows[0].positive_agreement.value, 0.0);
}

}  // namespace
}  // namespace covlm::audit
