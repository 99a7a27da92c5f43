// The reproducible audit sample: a frozen pool, strata allocated by largest remainder,
// and selection by hash rank, so anyone with the seed and the pool redraws the same items on any
// platform. Nothing here draws from <random>.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace covlm::audit {

struct PoolItem {
  std::string item_id;  // e.g. val_003446/L3/rel_distance_2
  std::string stratum;  // e.g. "L3|distance|val"; one stratum for every item means no strata
};

struct RankKey {
  std::uint64_t value = 0;
  std::string hex;  // the same 8 bytes as 16 lowercase hex digits, as persisted
};

struct StratumAllocation {
  std::string key;
  std::int64_t size = 0;       // N_h
  std::int64_t allocated = 0;  // k_h
};

struct SelectedItem {
  std::string item_id, stratum, rank_hex;
};

struct SampleResult {
  std::uint64_t seed = 0;
  std::int64_t pool_size = 0;
  std::string pool_digest;
  std::vector<StratumAllocation> strata;  // ascending by key
  std::vector<SelectedItem> selected;     // by (stratum, rank key, item id)
};

// SHA-256 hex of the item ids sorted bytewise and joined with '\n' (no trailing newline).
std::string pool_digest(std::vector<std::string> item_ids);

// The first 8 bytes of SHA-256("<seed>:<item_id>") as a big-endian integer, seed in decimal.
RankKey rank_key(std::uint64_t seed, std::string_view item_id);

// Hamilton's largest-remainder apportionment of n seats over strata of the given sizes: floor of
// n·N_h/N each, then one more seat to the largest remainders, ties by key ascending. n >= N
// allocates every item. Returns the strata in ascending key order. Throws std::invalid_argument
// on a negative n or size, or a repeated key.
std::vector<StratumAllocation> allocate_largest_remainder(std::vector<StratumAllocation> strata,
                                                          std::int64_t n);

// Draws n items: the allocation above, then the k_h lowest rank keys within each stratum.
// Throws std::invalid_argument on a repeated item id or a negative n.
SampleResult draw_sample(std::span<const PoolItem> pool, std::uint64_t seed, std::int64_t n);

}  // namespace covlm::audit
