// Prefix affinity (docs/vlm-client.md): requests that start with the same images (a frame's L2,
// L3 and L4 drafts; a CP prompt's four controls) carry one affinity key, and go to the server
// that last served the key, where vLLM's or SGLang's prefix cache still holds those images'
// tokens; a server computes a prefix only once instead of once per server it reaches.
//
// The key table is bounded (least recently used keys are forgotten first), and it also counts,
// per endpoint, the requests with a key and the image prefills (keys the endpoint had not been
// sent before, or had been forgotten): the prefix report of the drafting and eval summaries.
#pragma once

#include <cstddef>
#include <cstdint>
#include <list>
#include <string>
#include <unordered_map>
#include <vector>

#include "builder/vlm/endpoints.h"

namespace covlm::vlm {

// One endpoint's share of the requests that carried an affinity key.
struct PrefixCounts {
  std::string endpoint;  // without credentials
  int64_t requests = 0;  // attempts with a key started here
  int64_t prefills = 0;  // of those, the first of their key here: the images were prefilled
  int64_t warm() const { return requests - prefills; }
};

// Per endpoint and in total: requests, image prefills, and the share of requests whose key was
// already warm on the endpoint they went to. "" when no request had a key.
std::string describe_prefix(const std::vector<PrefixCounts>& counts);
// The warm share of all of them, 0..1 (0 when none had a key).
double warm_share(const std::vector<PrefixCounts>& counts);

class AffinityTable {
 public:
  AffinityTable(size_t endpoints, size_t max_keys);

  // The endpoint that last served the key, or -1 (no key, never seen, or forgotten).
  int home(const std::string& key) const;
  // An attempt carrying `key` started at `endpoint`: it becomes the key's home, and is counted
  // (a prefill when the endpoint had not been sent the key). Returns whether it was warm there.
  // An empty key is neither remembered nor counted.
  bool started(const std::string& key, int endpoint);

  size_t size() const { return index_.size(); }
  const std::vector<int64_t>& requests() const { return requests_; }
  const std::vector<int64_t>& prefills() const { return prefills_; }

 private:
  struct Entry {
    std::string key;
    int home = -1;
    std::vector<bool> warm;  // per endpoint: sent this key since it was last remembered
  };
  size_t endpoints_, max_keys_;
  std::list<Entry> lru_;  // most recent first
  std::unordered_map<std::string, std::list<Entry>::iterator> index_;
  std::vector<int64_t> requests_, prefills_;
};

// The endpoint for a request's next attempt: the key's home while it is healthy, has room and
// is among those the request has failed at least (EndpointPool::pick's spread), else the pool's
// least-loaded choice (which becomes the new home when the attempt starts). -1: wait.
// `table` null: no affinity (the pool's choice alone).
int pick_with_affinity(const EndpointPool& pool, const AffinityTable* table, const std::string& key,
                       const std::vector<uint16_t>& failures_here, Clock::time_point now);

}  // namespace covlm::vlm
