// Process-wide runtime set-up: threads and BLAS, and a description of both.
#pragma once

#include <string>

namespace codetalker {

struct RuntimeInfo {
  std::string version;        // codetalker version
  std::string torch_version;  // LibTorch the library was built against
  std::string blas;           // BLAS library actually loaded (path) and its self-description
  bool blas_is_reference = false;  // Debian's slow reference BLAS is in use
  int torch_threads = 0;      // LibTorch intra-op threads
  int blas_threads = 0;       // OpenBLAS threads (0 if unknown)
  int cores = 0;              // online CPUs
};

// Threads policy (measured on 2 cores, see docs/ARCHITECTURE.md, Threads): LibTorch keeps
// one intra-op thread and the pthread OpenBLAS its own pool of one thread per
// core, so matrix products use every core without the two pools fighting.
// `threads` > 0 (or else $CODETALKER_THREADS, see requested_threads) sets the BLAS pool size
// explicitly. Also keeps freed memory in the malloc heap (large tensors are otherwise
// page-faulted in anew on every pass).
void configure_runtime(int threads = 0);

// The BLAS pool size asked for: `threads` when > 0, else $CODETALKER_THREADS (a positive
// integer, e.g. 1 per process when several run side by side, as scripts/test.sh does),
// else 0 = the BLAS library's own default. A malformed variable is an Error naming it.
int requested_threads(int threads);

// Threads a parallel kernel of our own should use (the cached mode's half-precision products):
// the BLAS pool's size (OpenBLAS), else LibTorch's intra-op thread count.
int compute_threads();

// Puts the BLAS pool's threads to sleep now. The pthread OpenBLAS's threads otherwise spin
// (sched_yield) for ~0.13 s after every product, so a stream waiting for its next 0.1 s of
// audio keeps a second core busy all the time. The next product restarts the pool (~0.1 ms).
// Only while no other thread of the process is inside a BLAS call (the `stream` command's
// single session; not a server's concurrent sessions). A no-op for other BLAS libraries.
void park_blas_threads();

// A stretch of work, on one of several threads that share the BLAS pool (a server's requests),
// that may run BLAS products. While any section is alive the pool is left alone; the last one
// to end parks it (park_blas_threads), so that its threads do not spin through the wait for the
// next request or the next chunk of a live stream. A section starting during the park waits for
// it (~0.1 ms). Every BLAS user of such a process must be inside a section.
class BlasSection {
 public:
  BlasSection();
  ~BlasSection();
  BlasSection(const BlasSection&) = delete;
  BlasSection& operator=(const BlasSection&) = delete;
};

RuntimeInfo runtime_info();
std::string format_runtime_info(const RuntimeInfo& info);
// This process's peak resident set so far (VmHWM of /proc/self/status), MB; 0 where unknown.
double peak_rss_mb();

}  // namespace codetalker
