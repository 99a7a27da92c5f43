// The toolkit's random numbers (the synthetic generator, the shuffled controls, the audit's
// bootstrap): xoshiro256** seeded through splitmix64, with uniform, unbiased range and
// Box-Muller normal draws written here. std::*_distribution and std::shuffle are avoided on
// purpose: their output differs between standard libraries, and the synthetic tree must be
// byte-identical for a given seed on every compiler.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <string>

namespace covlm {

// One step of splitmix64 (Vigna): a good 64-bit mixer, used for seeding and hashing.
uint64_t splitmix64(uint64_t& state);
// Mixes several integers into one seed, order-sensitive: seed_of({seed, sequence, stream}).
uint64_t seed_of(std::initializer_list<uint64_t> parts);

// splitmix64 as a stream (Steele, Lea, Flood 2014), the generator Java's SplittableRandom uses.
struct SplitMix64 {
  uint64_t state = 0;
  uint64_t next() { return splitmix64(state); }
  // Uniform in [0, n) for n > 0: draws below 2^64 mod n are rejected, so there is no modulo bias.
  uint64_t below(uint64_t n);
};

class Rng {
 public:
  explicit Rng(uint64_t seed);

  uint64_t next();                       // xoshiro256**
  uint64_t below(uint64_t bound);        // [0, bound), unbiased (rejection), bound > 0
  double uniform();                      // [0, 1), 53 random bits
  double uniform(double lo, double hi);  // [lo, hi)
  int uniform_int(int lo, int hi);       // inclusive on both ends
  bool chance(double p);
  double normal();                       // standard normal, Box-Muller (one value per call)
  double normal(double mean, double sigma);
  double sign();                         // -1 or +1
  // A UUID-shaped token (8-4-4-4-12 lowercase hex, version 4, RFC 4122 variant).
  std::string uuid();

 private:
  uint64_t s_[4];
};

}  // namespace covlm
