#include "builder/util/rng.h"

#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>

namespace covlm {
namespace {
uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
}  // namespace

uint64_t splitmix64(uint64_t& state) {
  uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

uint64_t seed_of(std::initializer_list<uint64_t> parts) {
  uint64_t h = 0x6a09e667f3bcc909ULL;
  for (uint64_t p : parts) {
    uint64_t s = h ^ p;
    h = splitmix64(s);
  }
  return h;
}

namespace {
// Uniform in [0, n): rejecting the lowest 2^64 mod n values leaves a multiple of n outcomes.
template <class Next>
uint64_t unbiased_below(uint64_t n, Next next) {
  if (n == 0) throw std::invalid_argument("random draw below 0: empty range");
  const uint64_t reject_below = (0 - n) % n;
  for (;;) {
    const uint64_t x = next();
    if (x >= reject_below) return x % n;
  }
}
}  // namespace

uint64_t SplitMix64::below(uint64_t n) {
  return unbiased_below(n, [this] { return next(); });
}

Rng::Rng(uint64_t seed) {
  uint64_t s = seed;
  for (auto& w : s_) w = splitmix64(s);
}

uint64_t Rng::next() {
  const uint64_t result = rotl(s_[1] * 5, 7) * 9;
  const uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

uint64_t Rng::below(uint64_t bound) {
  return unbiased_below(bound, [this] { return next(); });
}

double Rng::uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

double Rng::uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

int Rng::uniform_int(int lo, int hi) {
  if (hi <= lo) return lo;
  const uint64_t span = static_cast<uint64_t>(static_cast<int64_t>(hi) - lo) + 1;
  // The modulo bias is below 2^-32 for the small spans the generator draws from.
  return lo + static_cast<int>(next() % span);
}

bool Rng::chance(double p) { return uniform() < p; }

double Rng::normal() {
  // 1 - uniform() lies in (0, 1], so the log is finite.
  const double u1 = 1.0 - uniform();
  const double u2 = uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

double Rng::normal(double mean, double sigma) { return mean + sigma * normal(); }

double Rng::sign() { return (next() >> 63) ? 1.0 : -1.0; }

std::string Rng::uuid() {
  const uint64_t a = next();
  const uint64_t b = next();
  const unsigned p1 = static_cast<unsigned>(a >> 32);
  const unsigned p2 = static_cast<unsigned>((a >> 16) & 0xffffU);
  const unsigned p3 = static_cast<unsigned>((a & 0x0fffU) | 0x4000U);
  const unsigned p4 = static_cast<unsigned>(((b >> 48) & 0x3fffU) | 0x8000U);
  const unsigned long long p5 = b & 0xffffffffffffULL;
  char buf[40];
  std::snprintf(buf, sizeof buf, "%08x-%04x-%04x-%04x-%012llx", p1, p2, p3, p4, p5);
  return buf;
}

}  // namespace covlm
