// A loopback server's stand-in for vLLM's prefix cache: an LRU of request prefixes (a hash of
// everything up to and including the request's first image) per server, and a cost per cold
// prefill, so a bench measures what the client's prefix affinity saves instead of assuming it.
// One per simulated server; thread-safe.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>

namespace covlm::testing {

class PrefixCacheSim {
 public:
  PrefixCacheSim(size_t max_prefixes, int cold_ms) : max_(max_prefixes), cold_ms_(cold_ms) {}

  // The prefix of a chat body: its messages up to the end of the first image's data URL (the
  // caption before it included; the sampling fields, which are no tokens, left out); the whole
  // body when it has no image.
  static std::string_view prefix_of(std::string_view body) {
    const size_t url = body.find("data:image/");
    if (url == std::string_view::npos) return body;
    const size_t end = body.find('"', url);
    size_t from = body.find("\"messages\"");
    if (from == std::string_view::npos || from > url) from = 0;
    return body.substr(from, (end == std::string_view::npos ? body.size() : end) - from);
  }

  // Looks the request's prefix up (and remembers it); returns the extra milliseconds its
  // prefill costs: 0 when warm.
  int arrive(std::string_view body) {
    const size_t h = std::hash<std::string_view>{}(prefix_of(body));
    std::lock_guard<std::mutex> l(m_);
    ++requests_;
    if (const auto it = index_.find(h); it != index_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second);
      return 0;
    }
    ++prefills_;
    if (index_.size() >= max_ && !lru_.empty()) {
      index_.erase(lru_.back());
      lru_.pop_back();
    }
    lru_.push_front(h);
    index_[h] = lru_.begin();
    return cold_ms_;
  }

  int64_t requests() const {
    std::lock_guard<std::mutex> l(m_);
    return requests_;
  }
  int64_t prefills() const {
    std::lock_guard<std::mutex> l(m_);
    return prefills_;
  }

 private:
  size_t max_;
  int cold_ms_;
  mutable std::mutex m_;
  std::list<size_t> lru_;
  std::unordered_map<size_t, std::list<size_t>::iterator> index_;
  int64_t requests_ = 0, prefills_ = 0;
};

}  // namespace covlm::testing
