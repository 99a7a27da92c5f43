// Retry timing for the VLM client: which failures are worth another attempt and how long to
// wait first. Capped exponential backoff with full jitter (AWS architecture blog, "Exponential
// Backoff and Jitter"): the wait before retry n is uniform in [0, min(cap, base * 2^(n-1))], so
// a burst of failed requests spreads out instead of returning in lockstep.
#pragma once

#include <cstdint>

namespace covlm::vlm {

// splitmix64 as a stream: small, seeded, and identical on every standard library (the std
// distributions are not), so a test with a fixed seed sees the same waits everywhere.
class JitterRng {
 public:
  explicit JitterRng(uint64_t seed) : state_(seed) {}
  uint64_t next();
  double uniform();  // [0, 1), 53 random bits

 private:
  uint64_t state_;
};

// Seconds to wait before retry number `retry` (1 = the first retry).
double full_jitter_delay_s(int retry, double base_s, double cap_s, JitterRng& rng);

// 429 (rate limited), 500 (engine error), 502/503/504 (proxy or overloaded engine).
bool is_retryable_http_status(long status);

}  // namespace covlm::vlm
