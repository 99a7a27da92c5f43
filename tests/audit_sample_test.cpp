#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "review/audit/audit_sample.h"

namespace covlm::audit {
namespace {

std::vector<PoolItem> make_pool(int count, const std::vector<std::string>& strata = {"all"}) {
  std::vector<PoolItem> pool;
  for (int i = 0; i < count; ++i)
    pool.push_back({"val_" + std::to_string(1000 + i) + "/L3/rel_distance_2",
                    strata[static_cast<std::size_t>(i) % strata.size()]});
  return pool;
}

std::vector<std::string> ids_of(const SampleResult& r) {
  std::vector<std::string> ids;
  for (const auto& s : r.selected) ids.push_back(s.item_id);
  return ids;
}

TEST(AuditSample, RankKeyPinnedToAnIndependentSha256) {
  // printf '7:item-1' | sha256sum  ->  bf44c4d940da3736 98e1c0d1...
  const RankKey key = rank_key(7, "item-1");
  EXPECT_EQ(key.hex, "bf44c4d940da3736");
  EXPECT_EQ(key.value, 0xbf44c4d940da3736ULL);
}

TEST(AuditSample, PoolDigestIsOverSortedIds) {
  // printf 'a\nb\nc' | sha256sum
  const std::string expected = "ea7fb08b7a2dc4619ffb7c7bb38d95a2047935fa165d71b12efd3852a2e6d0cc";
  EXPECT_EQ(pool_digest({"c", "a", "b"}), expected);
  EXPECT_EQ(pool_digest({"a", "b", "c"}), expected);
  EXPECT_NE(pool_digest({"a", "b"}), expected);
}

TEST(AuditSample, SameSeedAndPoolGiveTheSameSample) {
  const auto pool = make_pool(500, {"L3", "L4"});
  const SampleResult first = draw_sample(pool, 42, 100);
  auto shuffled = pool;
  std::reverse(shuffled.begin(), shuffled.end());  // input order must not matter
  const SampleResult again = draw_sample(shuffled, 42, 100);
  EXPECT_EQ(ids_of(first), ids_of(again));
  EXPECT_EQ(first.pool_digest, again.pool_digest);
  EXPECT_EQ(first.pool_size, 500);
  EXPECT_EQ(first.seed, 42u);
  EXPECT_EQ(first.selected.size(), 100u);
}

TEST(AuditSample, AnotherSeedGivesAnotherSample) {
  const auto pool = make_pool(500);
  const auto a = ids_of(draw_sample(pool, 1, 20));
  const auto b = ids_of(draw_sample(pool, 2, 20));
  EXPECT_NE(std::set<std::string>(a.begin(), a.end()), std::set<std::string>(b.begin(), b.end()));
}

TEST(AuditSample, AddingItemsKeepsTheExistingItemsRankOrder) {
  const auto pool = make_pool(200);
  auto bigger = pool;
  for (int i = 0; i < 50; ++i)
    bigger.push_back({"test_" + std::to_string(i) + "/L4/rationale", "all"});
  const auto before = ids_of(draw_sample(pool, 9, 200));
  const auto after_all = ids_of(draw_sample(bigger, 9, 250));
  std::vector<std::string> after;
  const std::set<std::string> old(before.begin(), before.end());
  std::copy_if(after_all.begin(), after_all.end(), std::back_inserter(after),
               [&](const std::string& id) { return old.contains(id); });
  EXPECT_EQ(before, after);
  EXPECT_NE(draw_sample(pool, 9, 1).pool_digest, draw_sample(bigger, 9, 1).pool_digest);
}

TEST(AuditSample, LargestRemainderHandExamples) {
  // Quotas 3.5, 2.1, 1.4: floors 3 + 2 + 1 = 6, the 7th seat to the largest remainder (A).
  auto alloc = allocate_largest_remainder({{"C", 20, 0}, {"A", 50, 0}, {"B", 30, 0}}, 7);
  ASSERT_EQ(alloc.size(), 3u);
  EXPECT_EQ(alloc[0].key, "A");
  EXPECT_EQ(alloc[0].allocated, 4);
  EXPECT_EQ(alloc[1].allocated, 2);
  EXPECT_EQ(alloc[2].allocated, 1);

  // Equal remainders 2/3 each: the two seats go to the first keys.
  alloc = allocate_largest_remainder({{"y", 10, 0}, {"x", 10, 0}, {"z", 10, 0}}, 2);
  EXPECT_EQ(alloc[0].allocated, 1);
  EXPECT_EQ(alloc[1].allocated, 1);
  EXPECT_EQ(alloc[2].allocated, 0);

  // Quotas 0.5 and 49.5: the tie goes to "A", which then holds its whole stratum and no more.
  alloc = allocate_largest_remainder({{"A", 1, 0}, {"B", 99, 0}}, 50);
  EXPECT_EQ(alloc[0].allocated, 1);
  EXPECT_EQ(alloc[1].allocated, 49);

  EXPECT_THROW(allocate_largest_remainder({{"A", 1, 0}, {"A", 2, 0}}, 1), std::invalid_argument);
}

TEST(AuditSample, AllocationSumsToNAndNeverExceedsAStratum) {
  const std::vector<StratumAllocation> strata = {
      {"L3|distance|val", 137, 0}, {"L3|signal|val", 12, 0}, {"L4|val", 61, 0},
      {"L3|intent|test", 3, 0},    {"L3|count|test", 88, 0}};
  for (std::int64_t n : {0, 1, 7, 50, 100, 300}) {
    SCOPED_TRACE(n);
    std::int64_t sum = 0;
    for (const auto& s : allocate_largest_remainder(strata, n)) {
      EXPECT_LE(s.allocated, s.size);
      EXPECT_GE(s.allocated, 0);
      sum += s.allocated;
    }
    EXPECT_EQ(sum, std::min<std::int64_t>(n, 301));
  }
}

TEST(AuditSample, StrataSelectTheLowestRanksInOrder) {
  const auto pool = make_pool(300, {"L3|val", "L3|val", "L4|val", "L3|test"});
  const SampleResult r = draw_sample(pool, 2024, 40);
  ASSERT_EQ(r.strata.size(), 3u);
  EXPECT_EQ(r.strata[0].key, "L3|test");
  EXPECT_EQ(r.strata[0].size, 75);
  EXPECT_EQ(r.strata[1].size, 150);
  EXPECT_EQ(r.strata[0].allocated, 10);
  EXPECT_EQ(r.strata[1].allocated, 20);
  EXPECT_EQ(r.strata[2].allocated, 10);
  ASSERT_EQ(r.selected.size(), 40u);

  std::map<std::string, std::vector<std::string>> ranks;  // every member's rank hex per stratum
  for (const auto& item : pool) ranks[item.stratum].push_back(rank_key(2024, item.item_id).hex);
  for (auto& [_, v] : ranks) std::sort(v.begin(), v.end());
  std::map<std::string, std::size_t> seen;
  for (std::size_t i = 0; i < r.selected.size(); ++i) {
    const SelectedItem& s = r.selected[i];
    EXPECT_EQ(s.rank_hex, rank_key(2024, s.item_id).hex);
    EXPECT_EQ(s.rank_hex, ranks[s.stratum][seen[s.stratum]++]);  // hex sorts like the integer
    if (i > 0) {
      EXPECT_LE(r.selected[i - 1].stratum, s.stratum);
    }
  }
}

TEST(AuditSample, NAtLeastThePoolSelectsEverything) {
  const auto pool = make_pool(30, {"a", "b", "c"});
  for (std::int64_t n : {30, 31, 1000}) {
    const SampleResult r = draw_sample(pool, 5, n);
    EXPECT_EQ(r.selected.size(), 30u);
    for (const auto& s : r.strata) EXPECT_EQ(s.allocated, s.size);
  }
}

TEST(AuditSample, RepeatedIdsAreRejected) {
  std::vector<PoolItem> pool = make_pool(5);
  pool.push_back(pool[2]);
  EXPECT_THROW(draw_sample(pool, 1, 3), std::invalid_argument);
  EXPECT_THROW(draw_sample(make_pool(5), 1, -1), std::invalid_argument);
}

TEST(AuditSample, EmptyPoolGivesAnEmptySample) {
  const SampleResult r = draw_sample({}, 1, 10);
  EXPECT_TRUE(r.selected.empty());
  EXPECT_TRUE(r.strata.empty());
  EXPECT_EQ(r.pool_digest, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

}  // namespace
}  // namespace covlm::audit
