// Portable deterministic random numbers for the synthetic dataset (the
// standard <random> distributions differ between standard libraries).
#pragma once

#include <cstdint>

namespace codetalker::data::synth {

inline uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(splitmix64(seed)) {}
  Rng(uint64_t seed, uint64_t stream) : s_(splitmix64(splitmix64(seed) ^ (stream * 0xd1b54a32d192ed03ULL))) {}
  uint64_t next() { s_ = splitmix64(s_); return s_; }
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }  // [0, 1)
  double uniform(double a, double b) { return a + (b - a) * uniform(); }

 private:
  uint64_t s_;
};

}  // namespace codetalker::data::synth
