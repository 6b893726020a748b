#include "codetalker/train/sampler.h"

#include <algorithm>
#include <numeric>
#include <random>
#include <string>

#include "codetalker/io/error.h"

namespace codetalker {

std::vector<int64_t> epoch_order(int64_t n, uint64_t seed, int64_t epoch) {
  std::vector<int64_t> order(static_cast<size_t>(n));
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed + static_cast<uint64_t>(epoch));
  std::shuffle(order.begin(), order.end(), rng);
  return order;
}

EpochSampler::EpochSampler(int64_t n, uint64_t seed, int64_t epoch, int64_t world, int64_t rank, int64_t accum,
                           int64_t start)
    : n_(n), world_(world), rank_(rank), accum_(accum), start_(start) {
  if (world < 1 || rank < 0 || rank >= world)
    throw Error("sampler: rank " + std::to_string(rank) + " outside a world of " + std::to_string(world));
  if (accum < 1) throw Error("grad_accum must be at least 1, got " + std::to_string(accum));
  if (start < 0 || start > n)
    throw Error("sampler: start position " + std::to_string(start) + " outside an epoch of " + std::to_string(n));
  order_ = epoch_order(n, seed, epoch);
  const int64_t per_step = world * accum;
  steps_ = (n - start + per_step - 1) / per_step;
}

int64_t EpochSampler::step_samples(int64_t step) const {
  const int64_t per_step = world_ * accum_;
  return std::max<int64_t>(0, std::min(per_step, n_ - start_ - step * per_step));
}

int64_t EpochSampler::end_of(int64_t step) const {
  return std::min(n_, start_ + (step + 1) * world_ * accum_);
}

std::vector<MicroBatch> EpochSampler::micro_batches(int64_t step) const {
  std::vector<MicroBatch> out;
  for (int64_t k = 0; k < accum_; ++k) {
    const int64_t pos = start_ + step * world_ * accum_ + k * world_ + rank_;
    if (pos < n_) out.push_back({pos, order_[static_cast<size_t>(pos)]});
  }
  return out;
}

uint64_t sample_seed(uint64_t seed, int64_t epoch, int64_t position) {
  // splitmix64 of the three values: well-spread seeds for neighbouring positions.
  auto mix = [](uint64_t z) {
    z += 0x9e3779b97f4a7c15ULL;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  };
  return mix(mix(mix(seed) ^ static_cast<uint64_t>(epoch)) ^ static_cast<uint64_t>(position));
}

}  // namespace codetalker
