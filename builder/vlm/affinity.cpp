#include "builder/vlm/affinity.h"

#include <cstdio>
#include <stdexcept>

namespace covlm::vlm {

AffinityTable::AffinityTable(size_t endpoints, size_t max_keys)
    : endpoints_(endpoints), max_keys_(max_keys), requests_(endpoints, 0), prefills_(endpoints, 0) {
  if (max_keys_ == 0) throw std::invalid_argument("vlm client: the affinity table needs room for at least one key");
}

int AffinityTable::home(const std::string& key) const {
  if (key.empty()) return -1;
  const auto it = index_.find(key);
  return it == index_.end() ? -1 : it->second->home;
}

bool AffinityTable::started(const std::string& key, int endpoint) {
  if (key.empty() || endpoint < 0 || static_cast<size_t>(endpoint) >= endpoints_) return false;
  const auto e = static_cast<size_t>(endpoint);
  auto it = index_.find(key);
  if (it != index_.end()) {
    lru_.splice(lru_.begin(), lru_, it->second);  // most recent first
  } else {
    if (index_.size() >= max_keys_) {
      index_.erase(lru_.back().key);
      lru_.pop_back();
    }
    lru_.push_front(Entry{key, -1, std::vector<bool>(endpoints_, false)});
    it = index_.emplace(key, lru_.begin()).first;
  }
  Entry& entry = *it->second;
  const bool warm = entry.warm[e];
  entry.warm[e] = true;
  entry.home = endpoint;
  ++requests_[e];
  if (!warm) ++prefills_[e];
  return warm;
}

double warm_share(const std::vector<PrefixCounts>& counts) {
  int64_t requests = 0, warm = 0;
  for (const auto& c : counts) {
    requests += c.requests;
    warm += c.warm();
  }
  return requests > 0 ? static_cast<double>(warm) / static_cast<double>(requests) : 0.0;
}

std::string describe_prefix(const std::vector<PrefixCounts>& counts) {
  int64_t requests = 0, prefills = 0;
  for (const auto& c : counts) {
    requests += c.requests;
    prefills += c.prefills;
  }
  if (requests == 0) return "";
  auto line = [](const std::string& who, int64_t r, int64_t p) {
    char b[96];
    std::snprintf(b, sizeof b, "%lld requests, %lld image prefills, %.1f %% warm", static_cast<long long>(r),
                  static_cast<long long>(p), r > 0 ? 100.0 * static_cast<double>(r - p) / static_cast<double>(r) : 0.0);
    return who + ": " + b;
  };
  std::string s = line("prefix", requests, prefills);
  if (counts.size() > 1)
    for (const auto& c : counts) s += "\n  " + line(c.endpoint, c.requests, c.prefills);
  return s;
}

int pick_with_affinity(const EndpointPool& pool, const AffinityTable* table, const std::string& key,
                       const std::vector<uint16_t>& failures_here, Clock::time_point now) {
  if (table != nullptr) {
    const int home = table->home(key);
    if (home >= 0 && pool.can_take(home, failures_here, now)) return home;
  }
  return pool.pick(failures_here, now);
}

}  // namespace covlm::vlm
