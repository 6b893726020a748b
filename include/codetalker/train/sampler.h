// Which training samples an optimizer step sees: the shuffled order of an epoch (the same
// on every rank), cut into optimizer steps and shared out to the ranks of a data-parallel
// run, each accumulating `accum` micro-batches (one sample each) per step.
//
// The ordering. Epoch e visits the n samples in order[] = shuffle(0..n-1) with
// std::mt19937_64(seed + e) (the single-process order of earlier releases). With W ranks
// and accumulation K, optimizer step j takes the positions [j·W·K, (j+1)·W·K) of order[]
// (the last step of an epoch takes what is left: steps = ceil(n / (W·K))), and micro-batch
// k of rank r in that step is the sample at position
//     j·W·K + k·W + r        (k = 0..K-1, r = 0..W-1; positions past n are skipped)
// so rank r sees order[r], order[r+W], order[r+2W], ... (PyTorch's DistributedSampler
// sharding, without its padding). Hence every sample is seen exactly once per epoch across
// the ranks, and W ranks × accumulation K visit per step exactly the samples that one
// process with accumulation W·K visits at that step (positions k' = k·W + r of its step).
// The gradient of a step is the mean over the samples of that step (each micro-batch's
// loss is scaled by 1/step_samples(j) and the ranks' gradients are summed), the same in
// both settings.
//
// A run resumed inside an epoch (stopped by max_steps) continues that epoch's order from the
// first position no step had taken (`start`): steps then take [start + j·W·K, ...), whatever W
// and K the resumed run uses.
#pragma once

#include <cstdint>
#include <vector>

namespace codetalker {

// The shuffled order of epoch `epoch` (the same on every rank).
std::vector<int64_t> epoch_order(int64_t n, uint64_t seed, int64_t epoch);

struct MicroBatch {
  int64_t position;  // in the epoch order (also what the per-sample RNG seed derives from)
  int64_t sample;    // index into the training samples
};

class EpochSampler {
 public:
  // Throws Error for world < 1, rank outside [0, world), accum < 1 or start outside [0, n].
  EpochSampler(int64_t n, uint64_t seed, int64_t epoch, int64_t world, int64_t rank, int64_t accum,
               int64_t start = 0);
  int64_t steps() const { return steps_; }                     // optimizer steps in the epoch
  int64_t step_samples(int64_t step) const;                    // samples of `step` over all ranks
  std::vector<MicroBatch> micro_batches(int64_t step) const;   // this rank's, in accumulation order
  int64_t end_of(int64_t step) const;                          // the first position after `step`

 private:
  std::vector<int64_t> order_;
  int64_t n_, world_, rank_, accum_, start_, steps_;
};

// The seed the random generator is set to before the forward pass of the sample at
// `position` of epoch `epoch`: dropout masks then depend only on (seed, epoch, position),
// not on which rank runs the sample or how many samples that rank ran before.
uint64_t sample_seed(uint64_t seed, int64_t epoch, int64_t position);

}  // namespace codetalker
