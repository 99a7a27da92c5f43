#include "review/audit/audit_sample.h"

#include <algorithm>
#include <map>
#include <numeric>
#include <stdexcept>
#include <tuple>

#include "builder/util/sha256.h"

namespace covlm::audit {

// std::string orders through char_traits<char>, which compares as unsigned char, so this sort is
// bytewise (and the digest identical) whatever the signedness of char on the platform.
std::string pool_digest(std::vector<std::string> item_ids) {
  std::sort(item_ids.begin(), item_ids.end());
  std::string joined;
  for (std::size_t i = 0; i < item_ids.size(); ++i) {
    if (i > 0) joined += '\n';
    joined += item_ids[i];
  }
  return sha256_hex(joined);
}

RankKey rank_key(std::uint64_t seed, std::string_view item_id) {
  std::string message = std::to_string(seed);
  message += ':';
  message += item_id;
  RankKey key{0, sha256_hex(message).substr(0, 16)};
  // Reading the hex digits in order is the big-endian reading of the 8 bytes.
  for (char h : key.hex)
    key.value = (key.value << 4) | static_cast<std::uint64_t>(h <= '9' ? h - '0' : h - 'a' + 10);
  return key;
}

std::vector<StratumAllocation> allocate_largest_remainder(std::vector<StratumAllocation> strata,
                                                          std::int64_t n) {
  if (n < 0) throw std::invalid_argument("allocate_largest_remainder: negative sample size");
  std::sort(strata.begin(), strata.end(),
            [](const auto& x, const auto& y) { return x.key < y.key; });
  std::int64_t total = 0;
  for (std::size_t i = 0; i < strata.size(); ++i) {
    if (strata[i].size < 0)
      throw std::invalid_argument("allocate_largest_remainder: negative size");
    if (i > 0 && strata[i].key == strata[i - 1].key)
      throw std::invalid_argument("allocate_largest_remainder: repeated stratum " + strata[i].key);
    total += strata[i].size;
  }
  if (n >= total) {
    for (auto& s : strata) s.allocated = s.size;
    return strata;
  }
  // Quotas n·N_h/N kept as exact integer quotient and remainder: a floating remainder could
  // break a tie differently on another platform. With n < N each floor is below N_h whenever
  // the remainder is positive, so the extra seat never exceeds the stratum.
  std::vector<std::int64_t> remainder(strata.size());
  std::int64_t seated = 0;
  for (std::size_t i = 0; i < strata.size(); ++i) {
    strata[i].allocated = n * strata[i].size / total;
    remainder[i] = n * strata[i].size % total;
    seated += strata[i].allocated;
  }
  std::vector<std::size_t> order(strata.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  // Strata are already in key order, so a stable sort on the remainder breaks ties by key.
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t x, std::size_t y) { return remainder[x] > remainder[y]; });
  for (std::size_t i = 0; seated < n; ++i, ++seated) ++strata[order[i]].allocated;
  return strata;
}

SampleResult draw_sample(std::span<const PoolItem> pool, std::uint64_t seed, std::int64_t n) {
  if (n < 0) throw std::invalid_argument("draw_sample: negative sample size");
  struct Ranked {
    RankKey key;
    const PoolItem* item;
  };
  std::map<std::string, std::vector<Ranked>> by_stratum;
  std::vector<std::string> ids;
  ids.reserve(pool.size());
  for (const auto& item : pool) {
    by_stratum[item.stratum].push_back({rank_key(seed, item.item_id), &item});
    ids.push_back(item.item_id);
  }
  SampleResult out;
  out.seed = seed;
  out.pool_size = static_cast<std::int64_t>(pool.size());
  out.pool_digest = pool_digest(ids);
  std::sort(ids.begin(), ids.end());
  if (const auto dup = std::adjacent_find(ids.begin(), ids.end()); dup != ids.end())
    throw std::invalid_argument("draw_sample: item " + *dup + " appears twice in the pool");

  std::vector<StratumAllocation> strata;
  for (const auto& [key, members] : by_stratum)
    strata.push_back({key, static_cast<std::int64_t>(members.size()), 0});
  out.strata = allocate_largest_remainder(std::move(strata), n);

  for (const auto& s : out.strata) {
    auto& members = by_stratum.at(s.key);
    std::sort(members.begin(), members.end(), [](const Ranked& x, const Ranked& y) {
      return std::tie(x.key.value, x.item->item_id) < std::tie(y.key.value, y.item->item_id);
    });
    for (std::int64_t i = 0; i < s.allocated; ++i) {
      const Ranked& r = members[static_cast<std::size_t>(i)];
      out.selected.push_back({r.item->item_id, s.key, r.key.hex});
    }
  }
  return out;
}

}  // namespace covlm::audit
