// Data-parallel training on PyTorch's own engine: a c10d process group (Gloo over TCP on
// CPUs) joined the way torchrun launches workers, and `codetalker train --nproc N`'s local
// launcher. docs/DISTRIBUTED.md says how to run it across machines.
#pragma once

#include <torch/nn/module.h>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace codetalker {

struct DistOptions {
  std::string backend = "gloo";  // gloo | nccl (nccl needs CUDA: a clear error otherwise)
  double timeout_s = 300;        // rendezvous and every collective: a dead or stuck peer → Error
};

// Throws Error for an unknown backend, and for nccl where LibTorch has no CUDA.
void check_backend(const DistOptions& opts);

// One rank of a data-parallel run. Every collective is called by all ranks in the same
// order; a failure (a peer exited, the timeout passed) throws Error naming this rank and
// the operation.
class Distributed {
 public:
  // Joins the group that torchrun's environment describes (MASTER_ADDR, MASTER_PORT, RANK,
  // WORLD_SIZE, LOCAL_RANK; TORCHELASTIC_USE_AGENT_STORE when torchrun's agent hosts the
  // store). nullptr when WORLD_SIZE is unset or 1 (a single process: nothing to join).
  static std::shared_ptr<Distributed> from_env(const DistOptions& opts);
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  int rank() const { return rank_; }
  int world() const { return world_; }
  int local_rank() const { return local_rank_; }

  // Parameters and buffers of rank 0 copied into every rank's module.
  void broadcast_module(torch::nn::Module& m);
  // Sums the gradients of `params` over the ranks (flattened into buckets of at most
  // bucket_bytes, all in flight at once). A gradient undefined on every rank stays
  // undefined; one defined on some rank is defined everywhere afterwards.
  void allreduce_gradients(const std::vector<torch::Tensor>& params, int64_t bucket_bytes = 25 << 20);
  // Sums named values over the ranks; the names are rank 0's (missing ones count 0).
  void allreduce_sums(std::map<std::string, double>& values);
  void barrier();

  // Seconds spent inside allreduce_gradients so far (benchmarks: the most that overlapping
  // communication with backward could save).
  double gradient_sync_seconds() const { return sync_s_; }

 private:
  struct Impl;
  explicit Distributed(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
  int rank_ = 0, world_ = 1, local_rank_ = 0;
  double sync_s_ = 0;
};

struct LaunchOptions {
  int nproc = 1;
  double kill_grace_s = 5;  // after one worker fails: SIGTERM the others, SIGKILL after this
};

// Starts nproc copies of `argv` (argv[0] an executable) with torchrun's environment on
// loopback (MASTER_ADDR 127.0.0.1, a free MASTER_PORT), waits for them and returns 0 when
// all succeed. When one fails, stops the others and throws Error naming the rank, its exit
// status and its error message (a worker's last "error:" line, read back from a file the
// worker writes: CODETALKER_WORKER_ERROR_FILE).
int launch_local_workers(const std::vector<std::string>& argv, const LaunchOptions& opts);

// In a worker started by launch_local_workers: records `message` for the launcher (no-op
// otherwise).
void report_worker_error(const std::string& message);

}  // namespace codetalker
