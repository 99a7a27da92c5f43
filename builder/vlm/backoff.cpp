#include "builder/vlm/backoff.h"

#include <algorithm>
#include <cmath>

namespace covlm::vlm {

uint64_t JitterRng::next() {
  uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

double JitterRng::uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

double full_jitter_delay_s(int retry, double base_s, double cap_s, JitterRng& rng) {
  // Clamp the exponent: 2^60 seconds is already far past any cap.
  const int exponent = std::clamp(retry - 1, 0, 60);
  const double ceiling = std::min(cap_s, base_s * std::ldexp(1.0, exponent));
  return std::max(0.0, ceiling) * rng.uniform();
}

bool is_retryable_http_status(long status) {
  return status == 429 || status == 500 || status == 502 || status == 503 || status == 504;
}

}  // namespace covlm::vlm
